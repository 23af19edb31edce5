import shutil

import numpy as np
import pytest
from conftest import ALL_MODALITIES, file_bytes, make_frame

from mmhub.cli import main
from mmhub.datasets import FrameTable, open_lerobot
from mmhub.datasets import recorder as recorder_module
from mmhub.datasets.compaction import compact, count_files, pack
from mmhub.datasets.format import episode_index_files, staging_dir, unfinished_write
from mmhub.datasets.recorder import DatasetRecorder, recover
from mmhub.datasets.validation import validate_dataset
from mmhub.suite import Episode

VIDEO = "observation.images.agentview"


def _episode(seed: int, length: int) -> Episode:
    rng = np.random.default_rng(seed)
    return Episode(
        [make_frame(ALL_MODALITIES, rng, f"task {seed % 2}") for _ in range(length)], {"seed": seed}
    )


@pytest.fixture(scope="module")
def per_episode(tmp_path_factory):
    """Four episodes as the recorder commits them: a data, video and episode-index file each."""
    root = tmp_path_factory.mktemp("compaction") / "ds"
    recorder = DatasetRecorder(root, ALL_MODALITIES)
    for seed in range(4):
        recorder.append(_episode(seed, 3 + seed))
    assert len(episode_index_files(root)) == 4
    return root


def _frames(root):
    """Every frame as stock LeRobot returns it, and every episode's video as the fast table decodes it."""
    stock = open_lerobot(root)
    items = [
        {k: v.numpy() if hasattr(v, "numpy") else v for k, v in stock[i].items()} for i in range(len(stock))
    ]
    table = FrameTable(root)
    return items, [table.video(VIDEO, e).numpy() for e in range(table.num_episodes)]


def _assert_same_frames(a, b):
    (items_a, videos_a), (items_b, videos_b) = a, b
    assert len(items_a) == len(items_b)
    for x, y in zip(items_a, items_b, strict=True):
        assert x.keys() == y.keys()
        for key in x:
            np.testing.assert_array_equal(x[key], y[key], err_msg=key)
    for x, y in zip(videos_a, videos_b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_pack_groups_consecutive_files_under_every_limit():
    assert pack([(1,), (1,), (1,), (5,), (1,)], (3,)) == [[0, 1], [2], [3], [4]]
    assert pack([(1, 10), (1, 10), (1, 10)], (9, 25)) == [[0, 1], [2]]  # the second limit binds
    assert pack([], (3,)) == []


def test_compaction_keeps_every_frame_and_packs_each_stream_into_one_file(per_episode, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(per_episode, root)
    before = _frames(root)
    result = compact(root)
    assert result.changed and result.files_after == count_files(root) < result.files_before
    for stream in ("data", f"videos/{VIDEO}", "meta/episodes"):
        assert len(list((root / stream).rglob("*.*"))) == 1, stream
    _assert_same_frames(before, _frames(root))
    assert validate_dataset(root) == [] and unfinished_write(root) is None
    packed = file_bytes(root)
    assert not compact(root).changed and file_bytes(root) == packed  # compact already: nothing written


def test_resume_appends_after_a_compacted_dataset_and_compacts_again(per_episode, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(per_episode, root)
    compact(root)
    DatasetRecorder(root, ALL_MODALITIES, resume=True).append(_episode(7, 5))
    appended = _frames(root)
    assert len(appended[1]) == 5 and appended[1][4].shape[0] == 5
    assert compact(root).changed
    _assert_same_frames(appended, _frames(root))
    assert validate_dataset(root) == []


def test_interrupted_compaction_leaves_the_dataset_as_it_was(per_episode, tmp_path, monkeypatch):
    root = tmp_path / "ds"
    shutil.copytree(per_episode, root)
    before = file_bytes(root)

    def die(*args, **kwargs):  # the videos are being joined when the process is killed
        raise KeyboardInterrupt

    monkeypatch.setattr("lerobot.datasets.video_utils.concatenate_video_files", die)
    with pytest.raises(KeyboardInterrupt):
        compact(root)
    assert file_bytes(root) == before and validate_dataset(root) == []
    assert unfinished_write(root) == staging_dir(root)
    monkeypatch.undo()
    assert recover(root) and compact(root).changed and validate_dataset(root) == []


def test_the_recorder_compacts_as_episode_files_accumulate(tmp_path, monkeypatch):
    monkeypatch.setattr(recorder_module, "COMPACT_AFTER_FILES", 3)
    root = tmp_path / "ds"
    recorder = DatasetRecorder(root, ALL_MODALITIES)
    for seed in range(5):
        recorder.append(_episode(seed, 2))
        assert len(episode_index_files(root)) < 3
    assert open_lerobot(root).num_episodes == 5 and validate_dataset(root) == []


def test_compact_command_refuses_a_damaged_dataset_and_changes_nothing(per_episode, tmp_path, capsys):
    root = tmp_path / "ds"
    shutil.copytree(per_episode, root)
    sorted((root / "data").rglob("*.parquet"))[1].write_bytes(b"PAR1")
    before = file_bytes(root)
    assert main(["compact", str(root)]) == 2
    assert "damaged" in capsys.readouterr().err and file_bytes(root) == before
    assert main(["compact", str(tmp_path / "absent")]) == 2


def test_compact_command_reports_the_file_counts(per_episode, tmp_path, capsys):
    root = tmp_path / "ds"
    shutil.copytree(per_episode, root)
    assert main(["compact", str(root)]) == 0
    assert f"compacted {root}:" in capsys.readouterr().out
    assert main(["compact", str(root)]) == 0 and "already compact" in capsys.readouterr().out
