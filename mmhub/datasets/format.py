"""The on-disk format of an mmhub dataset: where things are, and the readers of mmhub's own files.

An mmhub dataset is a LeRobot v3.0 dataset plus `meta/mmhub.json` (suite, collection config) and
`meta/mmhub_episodes.jsonl` (per-episode metadata). The recorder writes each episode into the
sibling folder `<root>.recording/` and swaps it in whole at its commit point (see
`mmhub.datasets.recorder`), so an interrupted write leaves nothing inside the dataset: its only
trace is that sibling (and `<root>.previous/` where the filesystem cannot swap two folders).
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
WORK_DIR = ".mmhub"  # private state in a dataset root (older recorders kept a journal); never published
STAGING_SUFFIX = ".recording"  # <root>.recording: the next version of a dataset, being written
PREVIOUS_SUFFIX = ".previous"  # <root>.previous: the last version, between two renames of a commit
SUITE_INFO = "meta/mmhub.json"
EPISODE_INFO = "meta/mmhub_episodes.jsonl"
INFO = "meta/info.json"
STATS = "meta/stats.json"
TASKS = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
RESERVED_EPISODE_KEYS = ("episode_index", "suite")  # the recorder sets these; metadata may not


def write_text_atomic(path: Path, text: str) -> None:
    """`path` holds its old text or `text`, never a part of it (`*.tmp` is never published)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json_atomic(path: Path, payload: Any) -> None:
    write_text_atomic(path, json.dumps(payload, indent=2, sort_keys=True))


def read_json(path: Path) -> Any:
    """A JSON file's content, or a DatasetError naming the file and what is wrong with it."""
    if not path.is_file():
        raise DatasetError(f"{path} is missing")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise DatasetError(f"{path} is not valid JSON ({error})") from error


def read_suite_info(root: Path) -> dict[str, Any]:
    path = Path(root) / SUITE_INFO
    if not path.exists():
        raise DatasetError(f"{root} is not an mmhub dataset: {SUITE_INFO} is missing")
    info = read_json(path)
    if not isinstance(info, dict) or not isinstance(info.get("suite"), str):
        raise DatasetError(f"{path} does not name the dataset's suite (no 'suite' string)")
    return info


def read_episode_info(root: Path) -> list[dict[str, Any]]:
    """Per-episode metadata (suite, seed, modality, variation, expert success, ...), one record per
    episode in episode order; a DatasetError names the line of a record that is not."""
    path = Path(root) / EPISODE_INFO
    if not path.exists():
        return []
    records = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as error:
            raise DatasetError(f"{path}, line {number}: not valid JSON ({error})") from error
        if not isinstance(record, dict) or record.get("episode_index") != len(records):
            found = record.get("episode_index") if isinstance(record, dict) else record
            raise DatasetError(
                f"{path}, line {number}: episode_index is {found!r}, expected {len(records)} "
                "(one record per episode, in order)"
            )
        records.append(record)
    return records


def staging_dir(root: Path) -> Path:
    return Path(root).with_name(Path(root).name + STAGING_SUFFIX)


def previous_dir(root: Path) -> Path:
    return Path(root).with_name(Path(root).name + PREVIOUS_SUFFIX)


def unfinished_write(root: Path) -> Path | None:
    """The folder an episode whose write did not finish left next to `root`, if there is one.
    The dataset itself is complete either way; `recorder.recover` removes it."""
    for leftover in (staging_dir(root), previous_dir(root)):
        if leftover.exists():
            return leftover
    return None


def local_dataset(path: Path) -> Path:
    """`path` if it is a LeRobot dataset folder, else a DatasetError saying why not."""
    if not (path / INFO).exists():
        if previous_dir(path).exists():  # a commit without an atomic swap stopped between its renames
            raise DatasetError(
                f"{path} is missing while {previous_dir(path).name} holds its last version; "
                "run `mmhub validate --repair` or `mmhub collect ... --resume` on it"
            )
        raise DatasetError(f"{path} is not a LeRobot dataset: {INFO} is missing")
    return path


def episode_index_files(root: Path) -> list[Path]:
    """LeRobot's episode index, `meta/episodes/*/*.parquet`, in chunk and file order."""
    return sorted((Path(root) / EPISODES_DIR).glob("*/*.parquet"))


def read_episode_index(root: Path, stats: bool = True):
    """The whole episode index as one Arrow table, read straight from its files (no `datasets`
    cache); `stats=False` leaves out the per-episode `stats/*` columns, as LeRobot's reader does."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = []
    for path in episode_index_files(root):
        columns = [c for c in pq.read_schema(path).names if stats or not c.startswith("stats/")]
        tables.append(pq.read_table(path, columns=columns))
    return pa.concat_tables(tables)


def lerobot_metadata(root: Path):
    """LeRobot's own metadata reader on a local dataset; a DatasetError names what it cannot read.

    LeRobot falls back to downloading from the Hub when a metadata file is missing, so the files it
    needs are checked here first: a damaged local folder must never turn into a Hub request."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    root = Path(root)
    info = read_json(root / INFO)
    if not isinstance(info, dict) or not isinstance(info.get("features"), dict):
        raise DatasetError(f"{root / INFO} has no 'features' table; it is not LeRobot dataset info")
    if (root / STATS).exists():
        read_json(root / STATS)
    if not (root / TASKS).is_file():
        raise DatasetError(f"{root}: {TASKS} is missing")
    if not episode_index_files(root):
        raise DatasetError(f"{root}: {EPISODES_DIR}/ holds no episode index (no parquet file)")
    try:
        return LeRobotDatasetMetadata(f"local/{root.name}", root=root)
    except Exception as error:  # LeRobot's readers raise anything from KeyError to ArrowInvalid
        raise DatasetError(
            f"{root}: LeRobot cannot read its metadata ({type(error).__name__}: {error})"
        ) from error


def data_files(root: Path, meta) -> list[Path]:
    """The parquet files the episode index refers to."""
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
