"""Opening mmhub datasets, deterministic episode splits, and the fast windowed training path.

Stock `LeRobotDataset` with `delta_timestamps` queries parquet per sample and decodes video per
sample, which is slow on small machines. `FrameTable` instead loads every low-dimensional column
once into tensors and decodes each episode's video once; `WindowedDataset` then cuts windows of
past and future frames by pure indexing. Stock LeRobot access keeps working on the same folder.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from mmhub.datasets.format import (
    VIDEO_BACKEND,
    DatasetError,
    data_files,
    read_episode_info,
    read_suite_info,
)
from mmhub.datasets.frame_cache import FrameCache
from mmhub.datasets.hub import resolve_dataset
from mmhub.datasets.validation import check_dataset

SPLITS = ("train", "val", "test")


def open_lerobot(root: str | Path, **kwargs: Any):
    """Stock `LeRobotDataset` on a local mmhub dataset (PyAV video decoding by default); a dataset
    `mmhub validate` refuses is refused here too (DatasetError)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = resolve_dataset(root)
    check_dataset(root)
    kwargs.setdefault("video_backend", VIDEO_BACKEND)
    return LeRobotDataset(f"local/{root.name}", root=root, **kwargs)


def split_episodes(
    num_episodes: int, fractions: Sequence[float] = (0.8, 0.1, 0.1), seed: int = 0
) -> dict[str, list[int]]:
    """Deterministic episode-level train/val/test split; val and test get one episode when they can."""
    if num_episodes < 1:
        raise DatasetError("cannot split a dataset with no episodes")
    order = np.random.default_rng(seed).permutation(num_episodes)
    n_val = max(1, round(fractions[1] * num_episodes)) if num_episodes >= 3 and fractions[1] > 0 else 0
    n_test = max(1, round(fractions[2] * num_episodes)) if num_episodes >= 3 and fractions[2] > 0 else 0
    n_train = num_episodes - n_val - n_test
    return {
        "train": sorted(order[:n_train].tolist()),
        "val": sorted(order[n_train : n_train + n_val].tolist()),
        "test": sorted(order[n_train + n_val :].tolist()),
    }


def select_episodes(root: Path, where: dict[str, str] | None) -> list[int]:
    """Episodes whose per-episode metadata matches every `key=value` in `where` (a value may list
    alternatives, `object=1,2`: any of them)."""
    info = read_episode_info(root)
    if not where:
        return [e["episode_index"] for e in info]
    for key in where:
        if info and key not in info[0]:
            raise DatasetError(f"episode metadata has no key {key!r}; it has {sorted(info[0])}")
    return [
        e["episode_index"]
        for e in info
        if all(str(e.get(k)).lower() in v.lower().split(",") for k, v in where.items())
    ]


def _column_to_numpy(column, shape: tuple[int, ...]) -> np.ndarray:
    import pyarrow as pa

    column = column.combine_chunks()
    values = column
    while pa.types.is_list(values.type) or pa.types.is_fixed_size_list(values.type):
        values = values.flatten()  # list<...> -> its values; the shape is fixed, so reshape after
    return values.to_numpy(zero_copy_only=False).reshape(len(column), *shape)


def _decode_images(column) -> torch.Tensor:
    """PNG images stored in parquet, decoded once: uint8 (N, 3, H, W)."""
    import io

    from PIL import Image

    images = [np.asarray(Image.open(io.BytesIO(cell["bytes"])).convert("RGB")) for cell in column.to_pylist()]
    return torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2).contiguous()


@dataclass
class EpisodeBounds:
    start: np.ndarray  # first global frame index of each episode
    end: np.ndarray  # one past its last frame


class FrameTable:
    """Every frame of a dataset in memory: low-dimensional features as tensors, videos decoded
    once per episode (lazily, then cached), tasks as strings. A dataset `mmhub validate` refuses is
    refused here too (DatasetError), whichever features are asked for."""

    def __init__(self, root: str | Path, keys: Sequence[str] | None = None) -> None:
        self.root = resolve_dataset(root)
        self.meta = check_dataset(self.root)
        self.suite = read_suite_info(self.root)["suite"]
        self.episode_info = read_episode_info(self.root)
        self.fps = self.meta.fps
        self.features = self.meta.features
        self.video_keys = list(self.meta.video_keys)
        wanted = list(keys) if keys is not None else list(self.features)
        unknown = [k for k in wanted if k not in self.features]
        if unknown:
            raise DatasetError(f"{self.root}: no features {unknown}; it has {sorted(self.features)}")
        episodes = self.meta.episodes
        self._load_columns([k for k in wanted if k not in self.video_keys], data_files(self.root, self.meta))
        self.bounds = EpisodeBounds(
            np.asarray(episodes["dataset_from_index"]), np.asarray(episodes["dataset_to_index"])
        )
        self._frame_caches: dict[str, FrameCache] = {}
        tasks = self.meta.tasks
        self.tasks = {int(i): str(t) for t, i in zip(tasks.index, tasks["task_index"], strict=True)}

    def _load_columns(self, keys: list[str], files: list[Path]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not files:
            raise DatasetError(f"{self.root}: no data files under data/")
        base = ["index", "episode_index", "frame_index", "task_index"]
        columns = list(dict.fromkeys(base + keys))
        try:
            table = pa.concat_tables([pq.read_table(f, columns=columns) for f in files])
        except (OSError, pa.ArrowException) as error:  # validated a moment ago: changed since
            raise DatasetError(f"{self.root}: cannot read its data files ({error})") from error
        table = table.sort_by("index")
        self.columns: dict[str, torch.Tensor] = {}
        for key in columns:
            shape = tuple(self.features[key]["shape"]) if key in self.features else (1,)
            if self.features.get(key, {}).get("dtype") == "image":
                self.columns[key] = _decode_images(table.column(key))
                continue
            array = _column_to_numpy(table.column(key), shape)
            self.columns[key] = torch.from_numpy(np.array(array))  # owned and writable
        self.num_frames = table.num_rows
        if not torch.equal(self.columns["index"].reshape(-1), torch.arange(self.num_frames)):
            raise DatasetError(f"{self.root}: frame indices are not contiguous; the dataset is damaged")

    @property
    def num_episodes(self) -> int:
        return len(self.bounds.start)

    def episode_frames(self, episode: int) -> range:
        return range(int(self.bounds.start[episode]), int(self.bounds.end[episode]))

    def episode_values(self, key: str, episode: int) -> torch.Tensor:
        """Every frame of one episode's low-dimensional feature `key`: (T, *shape)."""
        frames = self.episode_frames(episode)
        return self.columns[key][frames.start : frames.stop]

    def task(self, frame: int) -> str:
        return self.tasks[int(self.columns["task_index"][frame])]

    def video(self, key: str, episode: int) -> torch.Tensor:
        """All frames of one episode's video as uint8 (T, 3, H, W), decoded once (`FrameCache`)."""
        return torch.from_numpy(self._frames(key).episode(episode))

    def episode_images(self, key: str, episode: int, positions: Sequence[int]) -> torch.Tensor:
        """Frames at `positions` (0 the first, -1 the last) of one episode's image or video `key` as
        floats in [0, 1], (len(positions), 3, H, W). Decodes only those frames: `video` would decode
        and cache the whole episode, for every episode."""
        frames = self.episode_frames(episode)
        chosen = [frames[p] for p in positions]
        if key in self.columns:  # images stored in parquet, decoded already
            return self.columns[key][chosen].float() / 255
        if key not in self.video_keys:
            raise DatasetError(f"{self.root} has no image or video feature {key!r}")
        from lerobot.datasets.video_utils import decode_video_frames

        from .format import VIDEO_BACKEND, video_file

        meta = self.meta.episodes[episode]
        start = meta[f"videos/{key}/from_timestamp"]
        times = [start + (frame - frames.start) / self.fps for frame in chosen]
        return decode_video_frames(
            video_file(self.root, self.meta, meta, key), times, 1e-4, backend=VIDEO_BACKEND
        )

    def video_rows(self, key: str, frames: torch.Tensor) -> torch.Tensor:
        """Video `key` at dataset frame indices `frames` (any shape): uint8 (*frames.shape, 3, H, W)."""
        return torch.from_numpy(self._frames(key).rows(frames.numpy()))

    def _frames(self, key: str) -> FrameCache:
        if key not in self._frame_caches:
            self._frame_caches[key] = FrameCache(self, key)
        return self._frame_caches[key]


class WindowedDataset(Dataset):
    """Training samples with windows of past and future frames per feature.

    `windows` maps a feature to frame offsets (e.g. `{"observation.tactile": range(-5, 1),
    "annotation.object_angle": range(0, 21)}`). Offsets that leave the episode are clamped to its
    edge and flagged in `<key>_is_pad`, as LeRobot does; with `pad=False` such samples are dropped
    instead, so no window crosses an episode boundary.

    Video and image frames come as uint8 (3, H, W), not as LeRobot's floats in [0, 1]: converting
    a batch of frames costs more than indexing it (60 ms for 256 96x144 frames on one core here)
    and moves 4x the bytes, so a model converts them, on its own device (`image_batch` in the
    detector's processor does).
    """

    def __init__(
        self,
        table: FrameTable,
        windows: dict[str, Sequence[int]],
        episodes: Sequence[int] | None = None,
        pad: bool = True,
    ) -> None:
        self.table = table
        self.windows = {k: torch.as_tensor(list(v), dtype=torch.long) for k, v in windows.items()}
        for key in self.windows:
            if key not in table.columns and key not in table.video_keys:
                raise DatasetError(f"window on {key!r}, which the table did not load")
        episodes = list(range(table.num_episodes)) if episodes is None else list(episodes)
        self.episodes = episodes
        starts, ends, frames = [], [], []
        lo = min(int(v.min()) for v in self.windows.values())
        hi = max(int(v.max()) for v in self.windows.values())
        for ep in episodes:
            s, e = int(table.bounds.start[ep]), int(table.bounds.end[ep])
            first, last = (s, e) if pad else (s - min(lo, 0), e - max(hi, 0))
            for f in range(first, last):
                frames.append(f)
                starts.append(s)
                ends.append(e)
        self.frames = torch.as_tensor(frames, dtype=torch.long)
        self._start = torch.as_tensor(starts, dtype=torch.long)
        self._end = torch.as_tensor(ends, dtype=torch.long)

    def __len__(self) -> int:
        return len(self.frames)

    def current_values(self, key: str) -> torch.Tensor:
        """The low-dimensional feature `key` at each sample's current frame: (len(self), *shape)."""
        return self.table.columns[key][self.frames]

    def episode_values(self, key: str) -> list[torch.Tensor]:
        """`key` over every frame of each episode of this dataset, episode by episode."""
        return [self.table.episode_values(key, episode) for episode in self.episodes]

    def subset(self, rows: torch.Tensor) -> WindowedDataset:
        """The same windows on a selection of this dataset's samples (rows index `frames`)."""
        view = copy.copy(self)
        view.frames, view._start, view._end = self.frames[rows], self._start[rows], self._end[rows]
        return view

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self.get_batch(torch.as_tensor([i]), squeeze=True)

    def get_batch(self, rows: torch.Tensor, squeeze: bool = False) -> dict[str, Any]:
        """A whole batch by tensor indexing: the fast path the training loop uses."""
        frame = self.frames[rows]
        start, end = self._start[rows], self._end[rows]
        batch: dict[str, Any] = {"index": frame}
        for key, offsets in self.windows.items():
            wanted = frame[:, None] + offsets[None, :]
            clamped = torch.maximum(torch.minimum(wanted, end[:, None] - 1), start[:, None])
            if key in self.table.video_keys:
                values = self.table.video_rows(key, clamped)
            else:
                values = self.table.columns[key][clamped]
            if len(offsets) == 1 and int(offsets[0]) == 0:
                values = values[:, 0]
            batch[key] = values
            batch[f"{key}_is_pad"] = wanted != clamped
        batch["task"] = [self.table.task(int(f)) for f in frame]
        if squeeze:
            batch = {k: v[0] for k, v in batch.items()}
        return batch


def iterate_batches(
    dataset: WindowedDataset, batch_size: int, shuffle: bool, seed: int, shard: tuple[int, int] = (0, 1)
):
    """Batches by tensor indexing (no per-sample Python), reshuffled per call from `seed`.

    `shard=(rank, ranks)`: this rank's rows of every batch (every `ranks`-th from `rank`), so that
    data-parallel ranks together see the batches one process would; a last batch too small to give
    every rank a row is dropped then."""
    rank, ranks = shard
    n = len(dataset)
    order = torch.randperm(n, generator=torch.Generator().manual_seed(seed)) if shuffle else torch.arange(n)
    for i in range(0, n, batch_size):
        rows = order[i : i + batch_size]
        if len(rows) < ranks:
            return
        yield dataset.get_batch(rows[rank::ranks])
