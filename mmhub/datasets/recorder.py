"""Crash-safe episode recording through LeRobot's own `LeRobotDataset` writer.

LeRobot 0.4.4 writes parquet and video files at their final paths and a parquet file has no footer
until `finalize()`; stock `LeRobotDataset` reads every `data/*/*.parquet`, so one half-written file
makes the whole dataset unreadable. LeRobot therefore never writes into the live dataset. Every
episode is one transaction on the sibling folder `<root>.recording/`:

1. stage: the sibling becomes a copy of the dataset: hard links to its data, video and
   episode-index files (LeRobot's resume path starts new ones and never opens those again), real
   copies of everything else (LeRobot rewrites info.json, stats.json and tasks.parquet in place,
   which through a hard link would write into the live dataset);
2. write: LeRobot reopens the copy, adds the frames, saves and finalizes; the episode's mmhub
   metadata (and the collection config, when a batch starts) is written there too;
3. commit: the copy and `root` swap places in one atomic rename (RENAME_EXCHANGE), then the
   previous version, now at the sibling's path, is deleted.

So at every moment `root` is a finalized LeRobot dataset holding exactly the committed episodes,
and a killed write leaves nothing but the sibling, which `recover()` deletes. The first episode is
written into a fresh sibling and renamed onto `root` (absent or an empty folder). Where the
filesystem cannot swap two folders, a commit is two renames (root -> `<root>.previous`, sibling ->
root): between them `root` is absent for an instant, and `recover()` puts the previous version back.
"""

from __future__ import annotations

import ctypes
import errno
import functools
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from mmhub.datasets.compaction import compact
from mmhub.datasets.format import (
    EPISODE_INFO,
    EPISODES_DIR,
    INFO,
    RESERVED_EPISODE_KEYS,
    SUITE_INFO,
    VIDEO_BACKEND,
    WORK_DIR,
    episode_index_files,
    previous_dir,
    read_episode_index,
    read_episode_info,
    read_suite_info,
    staging_dir,
    write_json_atomic,
)
from mmhub.schema import SuiteSchema
from mmhub.suite import Episode

DEFAULT_VCODEC = "libsvtav1"
# Compact once this many episode-index files have accumulated: the cost of reopening a dataset for
# the next episode grows with its file count (~15 ms per file here), a compaction's with the size
# of the unfilled last file; 32 keeps both small.
COMPACT_AFTER_FILES = 32
LINKED = ("data", "videos", EPISODES_DIR)  # files LeRobot never reopens for writing: hard-linked
SCRATCH = ("images", WORK_DIR)  # LeRobot's temporary frame images, private state: never staged
RENAME_EXCHANGE, AT_FDCWD = 2, -100  # from <linux/fs.h>, <fcntl.h>


class DatasetExistsError(FileExistsError):
    pass


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one atomic step (Linux renameat2); False where the system cannot."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):  # not Linux, or a C library older than glibc 2.28
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP, errno.ENOTSUP):
        return False
    raise OSError(code, os.strerror(code), str(a), None, str(b))


def recover(root: Path) -> bool:
    """Undo an episode write that did not finish: put the last version back if a commit stopped
    between its two renames, and delete the staged copy. True if there was anything to undo."""
    root = Path(root)
    found = False
    previous = previous_dir(root)
    if previous.exists():
        if (root / INFO).exists():  # the commit finished; only its clean-up did not
            shutil.rmtree(previous)
        else:
            os.rename(previous, root)  # onto an absent root (or an empty folder), never a dataset
        found = True
    staging = staging_dir(root)
    if staging.exists():
        shutil.rmtree(staging)
        found = True
    return found


def _holds_files(path: Path) -> bool:
    return path.exists() and (not path.is_dir() or any(path.iterdir()))


def stage(root: Path, staging: Path) -> None:
    """Make `staging` a copy of the dataset at `root` that LeRobot can append to (see module doc)."""
    for folder, subfolders, files in os.walk(root):
        here = Path(folder)
        rel = here.relative_to(root)
        if rel == Path("."):
            subfolders[:] = [d for d in subfolders if d not in SCRATCH]
        (staging / rel).mkdir(parents=True, exist_ok=True)
        linked = any(rel.as_posix() == p or rel.as_posix().startswith(p + "/") for p in LINKED)
        for name in files:
            if name.endswith(".tmp"):
                continue
            if linked:
                try:
                    os.link(here / name, staging / rel / name)
                    continue
                except OSError:  # a filesystem without hard links: copy
                    pass
            shutil.copy2(here / name, staging / rel / name)


def commit(staging: Path, root: Path) -> None:
    """Make the staged copy the dataset: the commit point of a transaction on `root`."""
    if not _exchange(staging, root):  # the commit point ...
        previous = previous_dir(root)
        os.rename(root, previous)
        os.rename(staging, root)  # ... or, where folders cannot be swapped, this one
        staging = previous
    shutil.rmtree(staging)  # the version before


def _check_metadata(index: int, metadata: dict[str, Any]) -> None:
    """Per-episode metadata must be JSON and may not set what the recorder sets."""
    reserved = sorted(set(metadata) & set(RESERVED_EPISODE_KEYS))
    if reserved:
        raise ValueError(f"episode {index}: metadata keys {reserved} are reserved (the recorder sets them)")
    for key, value in metadata.items():
        if not isinstance(key, str):
            raise ValueError(f"episode {index}: metadata key {key!r} is not a string")
        try:
            json.dumps(value, allow_nan=False)
        except (TypeError, ValueError):
            raise ValueError(
                f"episode {index}: metadata {key!r} is a {type(value).__name__} ({str(value)[:60]}), "
                "not a JSON value (str, finite number, bool, None, or a list/dict of them)"
            ) from None


class DatasetRecorder:
    """Appends validated episodes of one suite to a LeRobot dataset at `root`."""

    def __init__(
        self,
        root: str | Path,
        schema: SuiteSchema,
        collect_config: dict[str, Any] | None = None,
        resume: bool = False,
        vcodec: str = DEFAULT_VCODEC,
    ) -> None:
        self.root = Path(root)
        self.schema = schema
        self.vcodec = vcodec
        self.repo_id = f"local/{self.root.name}"
        if _holds_files(self.root) or previous_dir(self.root).exists():
            if not resume:
                raise DatasetExistsError(
                    f"{self.root} already exists; pass --resume to continue it or choose another --root"
                )
            recover(self.root)
            self.suite_info = read_suite_info(self.root)
            if self.suite_info["suite"] != schema.suite:
                raise ValueError(
                    f"{self.root} holds suite {self.suite_info['suite']!r}, "
                    f"cannot resume it as {schema.suite!r}"
                )
            self.collect_config = self.suite_info.get("collect", {})
        else:  # absent or an empty folder: a new dataset
            shutil.rmtree(staging_dir(self.root), ignore_errors=True)  # a first episode that never landed
            self.collect_config = dict(collect_config or {})
            self.suite_info = {"suite": schema.suite, "schema_version": 1}

    def add_batch(self, first_episode: int, seed: int, options: dict[str, Any]) -> None:
        """Episodes from `first_episode` on are collected with new seed and options. The batch is
        written with its first episode, so a batch that records nothing leaves no trace."""
        if not (self.root / INFO).exists():
            raise FileNotFoundError(f"{self.root} does not exist; there is nothing to append to")
        batches = self.collect_config.setdefault("appended", [])
        batches.append({"from_episode": first_episode, "seed": seed, "options": options})

    @property
    def num_episodes(self) -> int:
        return len(read_episode_info(self.root)) if self.root.exists() else 0

    def append(self, episode: Episode) -> int:
        """Validate every frame and the metadata, then write the episode as one transaction; return
        its index. Nothing is written when anything is refused."""
        index = self.num_episodes
        if not episode.frames:
            raise ValueError(f"episode {index} has no frames")
        frames = [
            self.schema.validate_frame(frame, f"episode {index}, frame {i}")
            for i, frame in enumerate(episode.frames)
        ]
        _check_metadata(index, episode.metadata)
        record = {"episode_index": index, "suite": self.schema.suite, **episode.metadata}
        self._write(frames, record)
        if len(episode_index_files(self.root)) >= COMPACT_AFTER_FILES:
            compact(self.root)
        return index

    def _write(self, frames: list[dict], record: dict) -> None:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        staging = staging_dir(self.root)
        shutil.rmtree(staging, ignore_errors=True)
        first = not (self.root / INFO).exists()
        if first:
            dataset = LeRobotDataset.create(
                repo_id=self.repo_id,
                fps=self.schema.fps,
                features=self.schema.lerobot_features(),
                root=staging,
                robot_type=self.schema.robot_type,
                use_videos=True,
                vcodec=self.vcodec,
            )
        else:
            stage(self.root, staging)
            dataset = _appending_dataset_class()(
                self.repo_id, root=staging, vcodec=self.vcodec, video_backend=VIDEO_BACKEND
            )
        self._add_and_save(dataset, frames)
        write_json_atomic(staging / SUITE_INFO, {**self.suite_info, "collect": self.collect_config})
        with open(staging / EPISODE_INFO, "a") as f:
            f.write(json.dumps(record, sort_keys=True) + "\n")
        shutil.rmtree(staging / "images", ignore_errors=True)  # LeRobot's emptied frame folders
        if first:
            os.rename(staging, self.root)  # the commit point of the first episode
        else:
            commit(staging, self.root)

    @staticmethod
    def _add_and_save(dataset, frames: list[dict]) -> None:
        import datasets

        for frame in frames:
            dataset.add_frame(dict(frame))
        _scalars_as_scalars(dataset.episode_buffer, dataset.features)
        shown = not datasets.are_progress_bars_disabled()
        datasets.disable_progress_bars()  # a `Map:` bar per episode under the collection's own bar
        try:
            dataset.save_episode(parallel_encoding=False)
        finally:
            if shown:
                datasets.enable_progress_bars()
        dataset.finalize()
        _normal_scheduling()


def _scalars_as_scalars(buffer: dict, features: dict) -> None:
    """LeRobot validates a shape-(1,) feature as a (1,) array but stores it as a scalar column, and
    `datasets` converting each (1,) array to that scalar warns (an error in a future numpy): hand
    it the scalars."""
    for key, feature in features.items():
        values = buffer.get(key)
        if (
            tuple(feature["shape"]) == (1,)
            and isinstance(values, list)
            and values
            and isinstance(values[0], np.ndarray)
        ):
            buffer[key] = [value[0] for value in values]


@functools.cache
def _appending_dataset_class():
    """LeRobot's writer on an existing dataset, without what its reader does first.

    Stock `LeRobotDataset.__init__` loads every data file and the whole episode index through
    `datasets`, which converts them into a new Arrow cache under ~/.cache on every open: per episode
    written, seconds and disk (gigabytes over a long collection) that grow with the dataset.
    Appending needs only the episode index, read here straight into memory, and no frames."""
    from lerobot.datasets import lerobot_dataset
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    class AppendingDataset(LeRobotDataset):
        def __init__(self, *args, **kwargs) -> None:
            stock = lerobot_dataset.load_episodes
            lerobot_dataset.load_episodes = _episode_index_in_memory
            try:
                super().__init__(*args, **kwargs)
            finally:
                lerobot_dataset.load_episodes = stock

        def load_hf_dataset(self):
            return self.create_hf_dataset()  # empty: save_episode never reads frames back

        def _check_cached_episodes_sufficient(self) -> bool:
            return True  # the frames are on disk; only they were not loaded

    return AppendingDataset


def _episode_index_in_memory(root: Path):
    """LeRobot's `load_episodes` (the episode index without its per-episode stats) as an in-memory
    `datasets.Dataset`: nothing is written to the `datasets` cache."""
    import datasets

    return datasets.Dataset(datasets.table.InMemoryTable(read_episode_index(root, stats=False)))


def _normal_scheduling() -> None:
    """Undo what the SVT-AV1 encoder does when it may (as root): it leaves the encoding thread at
    real-time priority (SCHED_FIFO 99), and a recording process that then simulates or trains
    starves everything else on the machine."""
    if hasattr(os, "sched_setscheduler") and os.sched_getscheduler(0) != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
