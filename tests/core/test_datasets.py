import numpy as np
import pytest
import torch

from mmhub.datasets import (
    DatasetError,
    FrameTable,
    WindowedDataset,
    iterate_batches,
    open_lerobot,
    resolve_dataset,
    select_episodes,
    split_episodes,
)


def test_splits_are_deterministic_disjoint_and_complete():
    a, b = split_episodes(20, seed=3), split_episodes(20, seed=3)
    assert a == b
    assert sorted(a["train"] + a["val"] + a["test"]) == list(range(20))
    assert (len(a["train"]), len(a["val"]), len(a["test"])) == (16, 2, 2)
    assert split_episodes(20, seed=4) != a
    assert split_episodes(1)["train"] == [0]


def test_fast_table_matches_stock_lerobot(mountaincar_dataset):
    table = FrameTable(mountaincar_dataset)
    stock = open_lerobot(mountaincar_dataset)
    for i in (0, 57, table.num_frames - 1):
        item = stock[i]
        for key in ("observation.state", "action", "annotation.behaviour"):
            # LeRobot returns shape-(1,) features as scalars; the table keeps the declared shape
            torch.testing.assert_close(table.columns[key][i], item[key].reshape(-1))
        assert table.task(i) == item["task"]
        episode = int(item["episode_index"])
        frame = i - int(table.bounds.start[episode])
        video = table.video("observation.images.overview", episode)[frame].float() / 255
        torch.testing.assert_close(video, item["observation.images.overview"], atol=2 / 255, rtol=0)


def test_windows_pad_at_episode_edges_or_stay_inside(mountaincar_dataset):
    table = FrameTable(mountaincar_dataset)
    windows = {"observation.state": range(-5, 1), "action": range(0, 20)}
    padded = WindowedDataset(table, windows, episodes=[1])
    first = padded[0]
    assert first["observation.state"].shape == (6, 2) and first["action"].shape == (20, 3)
    assert first["observation.state_is_pad"].tolist() == [True] * 5 + [False]
    assert torch.equal(first["observation.state"][0], first["observation.state"][5])  # clamped to the edge
    inside = WindowedDataset(table, windows, episodes=[1], pad=False)
    length = len(table.episode_frames(1))
    assert len(padded) == length and len(inside) == length - 5 - 19
    for row in (0, len(inside) - 1):
        sample = inside[row]
        assert not sample["observation.state_is_pad"].any() and not sample["action_is_pad"].any()
    start = int(table.bounds.start[1])
    np.testing.assert_array_equal(
        inside[0]["observation.state"].numpy(), table.columns["observation.state"][start : start + 6].numpy()
    )


def test_batches_cover_every_sample_once(mountaincar_dataset):
    data = WindowedDataset(FrameTable(mountaincar_dataset), {"observation.state": [0], "action": [0]})
    seen = torch.cat([b["index"] for b in iterate_batches(data, 64, shuffle=True, seed=1)])
    assert sorted(seen.tolist()) == data.frames.tolist()


def test_episode_selection_by_metadata(mountaincar_dataset):
    top = select_episodes(mountaincar_dataset, {"behaviour": "top"})
    assert top and all(isinstance(i, int) for i in top)
    with pytest.raises(DatasetError, match="no key 'colour'"):
        select_episodes(mountaincar_dataset, {"colour": "red"})


def test_missing_and_non_datasets_are_named(tmp_path, mountaincar_dataset):
    with pytest.raises(DatasetError, match="not found"):
        resolve_dataset(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="meta/info.json is missing"):
        resolve_dataset(tmp_path / "empty")
    with pytest.raises(DatasetError, match=r"no features \['observation.tactile'\]"):
        FrameTable(mountaincar_dataset, keys=["observation.tactile"])


def test_video_windows_come_from_one_decoded_frame_file_kept_per_dataset_content(
    mountaincar_dataset, tmp_path, monkeypatch
):
    import shutil

    from lerobot.datasets import video_utils

    from mmhub.datasets.frame_cache import cache_root, content_digest

    key = "observation.images.overview"
    table = FrameTable(mountaincar_dataset, keys=["observation.state", key])
    windows = WindowedDataset(table, {key: [-1, 0]}, episodes=[2])
    batch = windows.get_batch(torch.arange(len(windows)))
    start = int(table.bounds.start[2])
    episode = table.video(key, 2)
    assert batch[key].dtype == torch.uint8  # converted by the model, on its device
    assert torch.equal(batch[key][:, 1], episode)  # frame t of every window, in order
    assert torch.equal(batch[key][1:, 0], episode[:-1])  # and t - 1
    assert batch[f"{key}_is_pad"][0].tolist() == [True, False]
    assert table._frames(key).decoded[2] == 1  # decoded on first use, episode by episode

    def no_decoding(*args, **kwargs):
        raise AssertionError("decoded again")

    monkeypatch.setattr(video_utils, "decode_video_frames", no_decoding)
    again = FrameTable(mountaincar_dataset, keys=[key])  # another process, the same dataset: the cache
    torch.testing.assert_close(again.video(key, 2), table.video(key, 2))
    assert torch.equal(again.video_rows(key, torch.tensor([[start]]))[0, 0], table.video(key, 2)[0])
    monkeypatch.undo()
    changed = tmp_path / "ds"
    shutil.copytree(mountaincar_dataset, changed)
    (changed / "videos").rglob("*.mp4").__next__().touch()  # a re-recorded video has a new mtime
    digest = content_digest(changed, FrameTable(changed).meta, key)
    assert digest != content_digest(mountaincar_dataset, table.meta, key)
    assert (cache_root() / content_digest(mountaincar_dataset, table.meta, key) / "frames.u8").exists()
