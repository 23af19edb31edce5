"""The on-disk format of an mmhub dataset: where things are, and the readers of mmhub's own files.

An mmhub dataset is a LeRobot v3.0 dataset plus `meta/mmhub.json` (suite, collection config),
`meta/mmhub_episodes.jsonl` (per-episode metadata) and the recorder's private `.mmhub/` folder
(journal and metadata backup of an episode being written; never published).
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

from mmhub.errors import DatasetError  # noqa: F401  (re-exported: datasets raise it)

REPO_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*/[A-Za-z0-9][A-Za-z0-9._-]*")  # ORG/NAME on a Hub
VIDEO_BACKEND = "pyav"  # decodes without system FFmpeg libraries (torchcodec needs them)
WORK_DIR = ".mmhub"  # recorder state inside a dataset root; never published
JOURNAL = f"{WORK_DIR}/journal.json"
META_BACKUP = f"{WORK_DIR}/meta_backup"
SUITE_INFO = "meta/mmhub.json"
EPISODE_INFO = "meta/mmhub_episodes.jsonl"


def write_json_atomic(path: Path, payload: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(payload, indent=2, sort_keys=True))
    os.replace(tmp, path)


def payload_files(root: Path) -> list[str]:
    """Data and video files: what a transaction may add and a rollback must remove."""
    return sorted(
        str(p.relative_to(root)) for d in ("data", "videos") for p in (root / d).rglob("*") if p.is_file()
    )


def read_suite_info(root: Path) -> dict[str, Any]:
    path = Path(root) / SUITE_INFO
    if not path.exists():
        raise FileNotFoundError(f"{root} is not an mmhub dataset: {SUITE_INFO} is missing")
    return json.loads(path.read_text())


def read_episode_info(root: Path) -> list[dict[str, Any]]:
    """Per-episode metadata (suite, seed, modality, variation, expert success, ...)."""
    path = Path(root) / EPISODE_INFO
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _same_tree(a: Path, b: Path) -> bool:
    files_a = {p.relative_to(a): p for p in a.rglob("*") if p.is_file()}
    files_b = {p.relative_to(b): p for p in b.rglob("*") if p.is_file()}
    return files_a.keys() == files_b.keys() and all(
        files_a[k].read_bytes() == files_b[k].read_bytes() for k in files_a
    )


def interrupted_write(root: Path) -> str | None:
    """State of an episode whose write did not finish: None if there is none; "leftovers" if the
    finished dataset is untouched (metadata as before, no new data or video file; only LeRobot's
    temporary frame images), so it reads exactly as before; "partial" otherwise (run `recover`)."""
    root = Path(root)
    if not (root / JOURNAL).exists():
        return None
    backup = root / META_BACKUP
    journal = json.loads((root / JOURNAL).read_text())
    untouched = backup.exists() and _same_tree(root / "meta", backup)
    return "leftovers" if untouched and payload_files(root) == journal["files"] else "partial"


def local_dataset(path: Path) -> Path:
    """`path` if it is a readable LeRobot dataset folder, else a DatasetError saying why not."""
    if not (path / "meta" / "info.json").exists():
        raise DatasetError(f"{path} is not a LeRobot dataset: meta/info.json is missing")
    if interrupted_write(path) == "partial":
        raise DatasetError(
            f"{path}: the recording stopped while committing an episode; "
            "run `mmhub validate --repair` or `mmhub collect ... --resume` on it first"
        )
    return path


def lerobot_metadata(root: Path):
    """LeRobot's own metadata reader on a local dataset."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    return LeRobotDatasetMetadata(f"local/{Path(root).name}", root=root)


def data_files(root: Path, meta) -> list[Path]:
    """The parquet files the episode index refers to (an unfinished episode's file is not one)."""
    pairs = sorted(
        {
            (int(c), int(f))
            for c, f in zip(meta.episodes["data/chunk_index"], meta.episodes["data/file_index"], strict=True)
        }
    )
    return [root / meta.data_path.format(chunk_index=c, file_index=f) for c, f in pairs]


def video_file(root: Path, meta, episode: dict[str, Any], key: str) -> Path:
    """The video file that holds `key` of one episode (a row of `meta.episodes`)."""
    return root / meta.video_path.format(
        video_key=key,
        chunk_index=episode[f"videos/{key}/chunk_index"],
        file_index=episode[f"videos/{key}/file_index"],
    )
