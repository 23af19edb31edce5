"""Decoded video frames on disk: every frame of a video feature in one memory-mapped uint8 array.

Training reads the same frames every epoch; decoding them again (or holding every episode as its
own tensor) is what kept windows with a video frame slow. A `FrameCache` holds one video feature of
one dataset as a (frames, 3, H, W) array indexed by the dataset's frame index, so a batch of
windows is one fancy-indexing operation. Episodes are decoded on first use and marked done only
after their frames are written, so a killed process costs at most the episode it was decoding,
and processes sharing a cache write the same bytes. The file is memory-mapped: the OS keeps it in
RAM when it fits and pages it from disk when it does not.

The cache folder is named by a digest of what the frames come from (the feature, its shape, the
episode index with its per-episode statistics and timestamps, and each video file's name, size
and modification time), so a dataset that changes, or is re-recorded at the same path, gets a new
one and never reads stale frames. It lives under `$MMHUB_CACHE` (default `~/.cache/mmhub`) in
`frames/`; deleting it is always safe.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from mmhub.datasets.format import INFO, VIDEO_BACKEND, episode_index_files, video_file


def cache_root() -> Path:
    return Path(os.environ.get("MMHUB_CACHE", Path.home() / ".cache" / "mmhub")) / "frames"


def content_digest(root: Path, meta, key: str) -> str:
    digest = hashlib.sha256(json.dumps([key, list(meta.features[key]["shape"])]).encode())
    digest.update((root / INFO).read_bytes())
    for path in episode_index_files(root):
        digest.update(path.read_bytes())
    for path in sorted((root / "videos" / key).rglob("*.mp4")):
        stat = path.stat()
        digest.update(f"{path.relative_to(root)}:{stat.st_size}:{stat.st_mtime_ns}".encode())
    return digest.hexdigest()[:32]


def _mapped(path: Path, shape: tuple[int, ...]) -> np.memmap:
    """A uint8 array file of `shape` (zeros, sparse on disk until written), created atomically."""
    if not path.exists():
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        np.memmap(tmp, dtype=np.uint8, mode="w+", shape=shape).flush()
        os.replace(tmp, path)
    return np.memmap(path, dtype=np.uint8, mode="r+", shape=shape)


class FrameCache:
    """One video feature of a `FrameTable`'s dataset, decoded per episode on first use."""

    def __init__(self, table, key: str) -> None:
        self.table, self.key = table, key
        height, width, channels = table.features[key]["shape"]
        folder = cache_root() / content_digest(table.root, table.meta, key)
        folder.mkdir(parents=True, exist_ok=True)
        self.frames = _mapped(folder / "frames.u8", (table.num_frames, channels, height, width))
        self.decoded = _mapped(folder / "decoded.u8", (table.num_episodes,))

    def rows(self, frames: np.ndarray) -> np.ndarray:
        """The frames at dataset frame indices `frames` (any shape): uint8 (*frames.shape, 3, H, W)."""
        flat = np.asarray(frames, dtype=np.int64).reshape(-1)
        episodes = np.unique(self.table.columns["episode_index"].numpy().reshape(-1)[flat])
        self.decode(episodes)
        return self.frames[flat].reshape(*np.shape(frames), *self.frames.shape[1:])

    def episode(self, episode: int) -> np.ndarray:
        """Every frame of one episode (a copy): uint8 (T, 3, H, W)."""
        self.decode([episode])
        frames = self.table.episode_frames(episode)
        return np.array(self.frames[frames.start : frames.stop])

    def decode(self, episodes) -> None:
        from lerobot.datasets.video_utils import decode_video_frames

        for episode in (int(e) for e in episodes):
            if self.decoded[episode]:
                continue
            row = self.table.meta.episodes[episode]
            frames = self.table.episode_frames(episode)
            start = row[f"videos/{self.key}/from_timestamp"]
            timestamps = [start + i / self.table.fps for i in range(len(frames))]
            path = video_file(self.table.root, self.table.meta, row, self.key)
            decoded = decode_video_frames(path, timestamps, 1e-4, backend=VIDEO_BACKEND)
            self.frames[frames.start : frames.stop] = (
                (decoded * 255).round().to("cpu").numpy().astype(np.uint8)
            )
            self.frames.flush()  # the frames are on disk before the episode is marked decoded
            self.decoded[episode] = 1
            self.decoded.flush()
