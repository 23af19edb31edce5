"""Crash-safe episode recording through LeRobot's own `LeRobotDataset` writer.

LeRobot 0.4.4 leaves a dataset unreadable until `finalize()` writes the parquet footers, so a
recording killed mid-way would lose everything. The recorder makes every episode its own
transaction instead:

- the first episode is written to a sibling folder and renamed into place (atomic);
- each later episode reopens the finalized dataset (LeRobot's resume path, which starts new
  data/video/meta files and never rewrites old ones), adds its frames, saves and finalizes;
  before it starts, a journal lists the files on disk and a copy of `meta/` is kept, so an
  interrupted save is rolled back by `recover()` to the last finished episode.

Between transactions the dataset on disk is always a valid, finalized LeRobot dataset.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

from mmhub.datasets.format import (
    EPISODE_INFO,
    JOURNAL,
    META_BACKUP,
    SUITE_INFO,
    WORK_DIR,
    payload_files,
    read_episode_info,
    read_suite_info,
    write_json_atomic,
)
from mmhub.schema import SuiteSchema
from mmhub.suite import Episode

DEFAULT_VCODEC = "libsvtav1"


class DatasetExistsError(FileExistsError):
    pass


def recover(root: Path) -> bool:
    """Roll an interrupted episode back; return True if there was one to roll back."""
    root = Path(root)
    journal_path = root / JOURNAL
    if not journal_path.exists():
        return False
    journal = json.loads(journal_path.read_text())
    kept = set(journal["files"])
    for rel in payload_files(root):
        if rel not in kept:
            (root / rel).unlink()
    shutil.rmtree(root / "images", ignore_errors=True)  # LeRobot's temporary frame PNGs
    backup = root / META_BACKUP
    if backup.exists():
        shutil.rmtree(root / "meta", ignore_errors=True)
        shutil.copytree(backup, root / "meta")
        shutil.rmtree(backup)
    journal_path.unlink()
    return True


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
        if self.root.exists():
            if not resume:
                raise DatasetExistsError(
                    f"{self.root} already exists; pass --resume to continue it or choose another --root"
                )
            recover(self.root)
            info = read_suite_info(self.root)
            if info["suite"] != schema.suite:
                raise ValueError(
                    f"{self.root} holds suite {info['suite']!r}, cannot resume it as {schema.suite!r}"
                )
            self.collect_config = info.get("collect", {})
        else:
            self.collect_config = dict(collect_config or {})
        shutil.rmtree(self._staging, ignore_errors=True)  # a first episode that never landed

    def add_batch(self, first_episode: int, seed: int, options: dict[str, Any]) -> None:
        """Record that episodes from `first_episode` on are collected with new seed and options."""
        if not self.root.exists():
            raise FileNotFoundError(f"{self.root} does not exist; there is nothing to append to")
        batches = self.collect_config.setdefault("appended", [])
        batches.append({"from_episode": first_episode, "seed": seed, "options": options})
        info = read_suite_info(self.root)
        write_json_atomic(self.root / SUITE_INFO, {**info, "collect": self.collect_config})

    @property
    def _staging(self) -> Path:
        return self.root.with_name(self.root.name + ".recording")

    @property
    def num_episodes(self) -> int:
        return len(read_episode_info(self.root)) if self.root.exists() else 0

    def append(self, episode: Episode) -> int:
        """Validate every frame, then write the episode as one transaction; return its index."""
        index = self.num_episodes
        if not episode.frames:
            raise ValueError(f"episode {index} has no frames")
        frames = [
            self.schema.validate_frame(frame, f"episode {index}, frame {i}")
            for i, frame in enumerate(episode.frames)
        ]
        record = {"episode_index": index, "suite": self.schema.suite, **episode.metadata}
        json.dumps(record)  # metadata must be JSON before anything is written
        if index == 0:
            self._write_first(frames, record)
        else:
            self._write_next(frames, record)
        return index

    def _write_first(self, frames: list[dict], record: dict) -> None:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        staging = self._staging
        shutil.rmtree(staging, ignore_errors=True)
        dataset = LeRobotDataset.create(
            repo_id=self.repo_id,
            fps=self.schema.fps,
            features=self.schema.lerobot_features(),
            root=staging,
            robot_type=self.schema.robot_type,
            use_videos=True,
            vcodec=self.vcodec,
        )
        self._add_and_save(dataset, frames)
        suite_info = {"suite": self.schema.suite, "schema_version": 1, "collect": self.collect_config}
        write_json_atomic(staging / SUITE_INFO, suite_info)
        (staging / EPISODE_INFO).write_text(json.dumps(record, sort_keys=True) + "\n")
        os.rename(staging, self.root)  # the commit point of the first episode

    def _write_next(self, frames: list[dict], record: dict) -> None:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        work = self.root / WORK_DIR
        work.mkdir(exist_ok=True)
        shutil.rmtree(self.root / META_BACKUP, ignore_errors=True)
        shutil.copytree(self.root / "meta", self.root / META_BACKUP)
        write_json_atomic(
            self.root / JOURNAL,
            {"episode_index": record["episode_index"], "files": payload_files(self.root)},
        )
        dataset = LeRobotDataset(self.repo_id, root=self.root, vcodec=self.vcodec, video_backend="pyav")
        self._add_and_save(dataset, frames)
        with open(self.root / EPISODE_INFO, "a") as f:
            f.write(json.dumps(record, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())
        (self.root / JOURNAL).unlink()  # the commit point of this episode
        shutil.rmtree(self.root / META_BACKUP, ignore_errors=True)

    @staticmethod
    def _add_and_save(dataset, frames: list[dict]) -> None:
        for frame in frames:
            dataset.add_frame(dict(frame))
        dataset.save_episode(parallel_encoding=False)
        dataset.finalize()
