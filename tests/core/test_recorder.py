import json
import shutil

import numpy as np
import pytest
from conftest import ALL_MODALITIES, file_bytes, make_frame

from mmhub.datasets import FrameTable, open_lerobot
from mmhub.datasets.format import staging_dir, unfinished_write
from mmhub.datasets.recorder import DatasetExistsError, DatasetRecorder, read_episode_info, recover
from mmhub.datasets.validation import validate_dataset
from mmhub.schema import FrameError
from mmhub.suite import Episode


def _episode(seed: int, length: int, task: str) -> Episode:
    rng = np.random.default_rng(seed)
    return Episode(
        [make_frame(ALL_MODALITIES, rng, task) for _ in range(length)],
        {"seed": seed, "teaching_modality": "teleop", "variation": False, "expert_success": True},
    )


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec") / "all"
    episodes = [_episode(0, 6, "insert the bracket"), _episode(1, 4, "put the bracket on the pegs")]
    recorder = DatasetRecorder(root, ALL_MODALITIES)
    for episode in episodes:
        recorder.append(episode)
    return root, episodes


def test_every_modality_reads_back_exactly(recorded):
    root, episodes = recorded
    frames = [f for e in episodes for f in e.frames]
    table = FrameTable(root)
    assert table.num_episodes == 2 and table.num_frames == len(frames)
    for key in (
        "observation.state",
        "observation.joints",
        "observation.tcp",
        "observation.wrench",
        "observation.tactile",
        "observation.environment_state",
        "action",
        "annotation.phase",
        "annotation.target_index",
    ):
        np.testing.assert_array_equal(table.columns[key].numpy(), np.stack([f[key] for f in frames]))
    assert [table.task(i) for i in range(len(frames))] == [f["task"] for f in frames]
    stock = open_lerobot(root)
    for i in (0, 7):  # an `image` feature is stored losslessly as PNG in parquet
        expected = frames[i]["observation.images.wrist_left"].transpose(2, 0, 1) / 255
        np.testing.assert_allclose(stock[i]["observation.images.wrist_left"].numpy(), expected, atol=1e-6)
        video = table.video("observation.images.agentview", 0 if i < 6 else 1)
        assert video.shape[1:] == (3, 32, 48)  # video is lossy: shape and range, not bytes
    assert read_episode_info(root)[1] == {
        "episode_index": 1,
        "suite": "all_modalities",
        "seed": 1,
        "teaching_modality": "teleop",
        "variation": False,
        "expert_success": True,
    }
    assert validate_dataset(root) == []


def test_bad_frame_is_refused_and_nothing_written_is_lost(recorded, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(recorded[0], root)
    before = file_bytes(root)
    bad = _episode(2, 5, "insert")
    bad.frames[3]["observation.wrench"] = np.full(12, np.inf, dtype=np.float32)
    recorder = DatasetRecorder(root, ALL_MODALITIES, resume=True)
    with pytest.raises(FrameError, match="episode 2, frame 3: observation.wrench has non-finite"):
        recorder.append(bad)
    assert file_bytes(root) == before
    assert validate_dataset(root) == []


def test_existing_dataset_needs_resume(recorded):
    with pytest.raises(DatasetExistsError, match="--resume"):
        DatasetRecorder(recorded[0], ALL_MODALITIES)


def test_interrupted_save_leaves_the_dataset_as_it_was(recorded, tmp_path, monkeypatch):
    root = tmp_path / "copy"
    shutil.copytree(recorded[0], root)
    before = file_bytes(root)
    recorder = DatasetRecorder(root, ALL_MODALITIES, resume=True)

    def die(dataset, frames):  # write part of the episode, then "crash" before finalize
        for frame in frames:
            dataset.add_frame(dict(frame))
        dataset.save_episode(parallel_encoding=False)
        raise KeyboardInterrupt

    monkeypatch.setattr(DatasetRecorder, "_add_and_save", staticmethod(die))
    with pytest.raises(KeyboardInterrupt):
        recorder.append(_episode(3, 5, "insert"))
    assert file_bytes(root) == before  # no repair needed
    assert validate_dataset(root) == [] and open_lerobot(root).num_episodes == 2
    assert unfinished_write(root) == staging_dir(root)  # the half-written copy, beside the dataset
    assert recover(root) and unfinished_write(root) is None and not recover(root)
    monkeypatch.undo()
    DatasetRecorder(root, ALL_MODALITIES, resume=True).append(_episode(3, 5, "insert"))
    assert open_lerobot(root).num_episodes == 3
    assert json.loads((root / "meta" / "info.json").read_text())["total_frames"] == 15


def test_resume_refuses_another_suite(recorded):
    from dataclasses import replace

    with pytest.raises(ValueError, match="holds suite 'all_modalities'"):
        DatasetRecorder(recorded[0], replace(ALL_MODALITIES, suite="insertion"), resume=True)


def test_recording_leaves_the_process_at_normal_scheduling_priority(tmp_path):
    import os

    from mmhub.collect import collect

    # SVT-AV1 raises a root process to SCHED_FIFO 99 while it encodes; the recorder undoes it
    collect("mountaincar", 1, tmp_path / "ds", workers=1, progress=False)
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_appending_reads_nothing_into_the_datasets_cache(recorded, tmp_path, monkeypatch):
    import datasets

    root = tmp_path / "copy"
    shutil.copytree(recorded[0], root)

    def cached_read(*args, **kwargs):  # what stock LeRobot's reader does on every open
        raise AssertionError("an append converted parquet files into the datasets cache")

    monkeypatch.setattr(datasets.Dataset, "from_parquet", cached_read)
    DatasetRecorder(root, ALL_MODALITIES, resume=True).append(_episode(4, 3, "insert"))
    monkeypatch.undo()
    assert open_lerobot(root).num_episodes == 3 and validate_dataset(root) == []


def test_runtime_keys_other_than_the_instruction_are_not_recorded(tmp_path):
    import dataclasses

    schema = dataclasses.replace(
        ALL_MODALITIES, runtime_keys={"task": "the instruction", "goal": "privileged, for scripted policies"}
    )
    episode = _episode(0, 3, "insert the bracket")
    for frame in episode.frames:
        frame["goal"] = np.ones(2, np.float32)
    DatasetRecorder(tmp_path / "ds", schema).append(episode)
    frame = open_lerobot(tmp_path / "ds")[0]
    assert "goal" not in frame and frame["task"] == "insert the bracket"
