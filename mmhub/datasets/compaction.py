"""Compaction: rewrite the recorder's one-file-per-episode layout into LeRobot's chunked one.

The recorder commits every episode as its own data, video and episode-index file (the price of
crash safety, see `mmhub.datasets.recorder`), and stock LeRobot opens a dataset in time that grows
with its file count. Compaction packs consecutive files of each stream into files of up to the
dataset's own size limits (`data_files_size_in_mb`, `video_files_size_in_mb` in info.json), as
LeRobot's writer would have, and video files also up to `MAX_VIDEO_FRAMES` frames (random access
by stock LeRobot slows with the frames in a file, see there): parquet tables are concatenated,
videos are joined without re-encoding (LeRobot's `concatenate_video_files`), and the episode index
is rewritten to point at the new files and time offsets. Frame contents, episode and frame
indices, tasks and stats do not change.

Files are packed greedily in episode order and a file that stays alone in its group is linked, not
rewritten, so compacting a compacted dataset again rewrites only its unfilled tail. It is one
recorder transaction: the new version is built in `<root>.recording/` and swapped in whole, so an
interrupted compaction leaves the dataset as it was (and `recover()` removes the half-built copy).
"""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from mmhub.datasets.format import (
    EPISODES_DIR,
    INFO,
    episode_index_files,
    lerobot_metadata,
    read_episode_index,
    read_json,
    staging_dir,
)

EPISODES_FILE_MB = 100  # LeRobot's own limit for episode-index files (DEFAULT_DATA_FILE_SIZE_IN_MB)
# Stock LeRobot opens a video file for every sample it reads, and opening parses the file's index of
# every frame: ~0.5 us per frame here (4 ms at 5,500 frames against 1.4 ms for one 200-frame
# episode). Small frames fill 200 MB with 100,000+ of them, so a video file also stops at this many.
MAX_VIDEO_FRAMES = 8192


@dataclass(frozen=True)
class Compaction:
    files_before: int
    files_after: int

    @property
    def changed(self) -> bool:
        return self.files_after != self.files_before


def count_files(root: Path) -> int:
    return sum(len(files) for _, _, files in os.walk(root))


def pack(sizes: list[tuple[float, ...]], limits: tuple[float, ...]) -> list[list[int]]:
    """Consecutive groups of items whose sizes add up to less than `limits` in every dimension (an
    item over a limit is a group of its own), in order."""
    groups: list[list[int]] = []
    totals = [0.0] * len(limits)
    for i, size in enumerate(sizes):
        if groups and all(t + s < limit for t, s, limit in zip(totals, size, limits, strict=True)):
            groups[-1].append(i)
            totals = [t + s for t, s in zip(totals, size, strict=True)]
        else:
            groups.append([i])
            totals = list(size)
    return groups


def compact(root: str | Path, progress: bool = False) -> Compaction:
    """Pack the dataset at `root` into as few files as its size limits allow (see module doc)."""
    from mmhub.datasets.recorder import commit, recover, stage

    root = Path(root)
    recover(root)
    meta = lerobot_metadata(root)  # a DatasetError names what is unreadable; nothing is written
    info = read_json(root / INFO)
    episodes = read_episode_index(root)
    before = count_files(root)
    streams = _streams(root, meta, info, episodes)
    index_groups = _meta_groups(root, episodes.num_rows)
    if all(len(groups) == len(sources) for sources, groups in streams.values()) and len(
        episode_index_files(root)
    ) == len(index_groups):
        return Compaction(before, before)  # nothing to pack: write nothing

    staging = staging_dir(root)
    shutil.rmtree(staging, ignore_errors=True)
    stage(root, staging)
    for folder in ("data", "videos", EPISODES_DIR):
        shutil.rmtree(staging / folder, ignore_errors=True)
    chunks = int(info["chunks_size"])
    columns = {name: episodes.column(name).to_pylist() for name in episodes.column_names}
    work = sum(len(sources) for sources, _ in streams.values())
    with tqdm(total=work, desc=f"compact {root.name}", unit="file", disable=not progress) as bar:
        for stream, (sources, groups) in streams.items():
            moved = _write_stream(root, stream, sources, groups, staging, meta, chunks, bar)
            _repoint(columns, stream, moved)
    _write_episode_index(staging, index_groups, episodes.schema, columns, chunks)
    lerobot_metadata(staging)  # LeRobot reads the new version before it replaces the old one
    commit(staging, root)
    return Compaction(before, count_files(root))


def _streams(root: Path, meta, info: dict, episodes) -> dict[str, tuple[list[tuple[int, int]], list]]:
    """Per stream ("data" or a video key): its source files in episode order and their packing."""
    streams = {}
    for stream in ["data", *meta.video_keys]:
        prefix = "data" if stream == "data" else f"videos/{stream}"
        pairs = zip(
            episodes.column(f"{prefix}/chunk_index").to_pylist(),
            episodes.column(f"{prefix}/file_index").to_pylist(),
            strict=True,
        )
        pairs = list(pairs)
        sources = list(dict.fromkeys(pairs))  # unique, in episode order
        megabytes = [_size_mb(_path(root, meta, stream, pair)) for pair in sources]
        if stream == "data":
            sizes, limits = [(mb,) for mb in megabytes], (float(info["data_files_size_in_mb"]),)
        else:
            frames = dict.fromkeys(sources, 0)
            for pair, length in zip(pairs, episodes.column("length").to_pylist(), strict=True):
                frames[pair] += length
            sizes = [(mb, frames[pair]) for mb, pair in zip(megabytes, sources, strict=True)]
            limits = (float(info["video_files_size_in_mb"]), MAX_VIDEO_FRAMES)
        streams[stream] = (sources, pack(sizes, limits))
    return streams


def _path(root: Path, meta, stream: str, pair: tuple[int, int]) -> Path:
    chunk, file = pair
    if stream == "data":
        return root / meta.data_path.format(chunk_index=chunk, file_index=file)
    return root / meta.video_path.format(video_key=stream, chunk_index=chunk, file_index=file)


def _size_mb(path: Path) -> float:
    return path.stat().st_size / 2**20


def _write_stream(root, stream, sources, groups, staging, meta, chunks, bar) -> dict:
    """Write one stream's packed files into `staging`; return source file -> (new file, offset in s)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.utils import update_chunk_file_indices
    from lerobot.datasets.video_utils import concatenate_video_files, get_video_duration_in_s

    moved = {}
    target = (0, 0)
    for group in groups:
        paths = [_path(root, meta, stream, sources[i]) for i in group]
        out = _path(staging, meta, stream, target)
        out.parent.mkdir(parents=True, exist_ok=True)
        offset = 0.0
        for i, path in zip(group, paths, strict=True):
            moved[sources[i]] = (target, offset)
            if stream != "data":
                offset += get_video_duration_in_s(path)
        if len(paths) == 1:
            os.link(paths[0], out)  # a file that stays whole is not rewritten
        elif stream == "data":
            pq.write_table(pa.concat_tables([pq.read_table(p) for p in paths]), out, compression="snappy")
        else:
            with _quiet_libav():
                concatenate_video_files(paths, out)
        target = update_chunk_file_indices(*target, chunks)
        bar.update(len(group))
    return moved


@contextmanager
def _quiet_libav():
    """libav's mp4 muxer logs a line per joined file ("moving the moov atom ...")."""
    import av.logging

    level = av.logging.get_level()
    av.logging.set_level(av.logging.ERROR)
    try:
        yield
    finally:
        av.logging.set_level(level)


def _repoint(columns: dict[str, list], stream: str, moved: dict) -> None:
    """Point the episode index at the packed files (and shift video timestamps by their offset)."""
    prefix = "data" if stream == "data" else f"videos/{stream}"
    chunk_col, file_col = columns[f"{prefix}/chunk_index"], columns[f"{prefix}/file_index"]
    for row, source in enumerate(zip(chunk_col, file_col, strict=True)):
        (chunk, file), offset = moved[source]
        chunk_col[row], file_col[row] = chunk, file
        if stream != "data":
            columns[f"{prefix}/from_timestamp"][row] += offset
            columns[f"{prefix}/to_timestamp"][row] += offset


def _meta_groups(root: Path, rows: int) -> list[list[int]]:
    """Rows of the episode index per file, sized like LeRobot's own episode-index files."""
    per_row = sum(_size_mb(p) for p in episode_index_files(root)) / max(rows, 1)
    return pack([(per_row,)] * rows, (EPISODES_FILE_MB,))


def _write_episode_index(staging: Path, groups, schema, columns: dict[str, list], chunks: int) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.utils import DEFAULT_EPISODES_PATH, update_chunk_file_indices

    target = (0, 0)
    for group in groups:
        part = {name: [values[i] for i in group] for name, values in columns.items()}
        part["meta/episodes/chunk_index"] = [target[0]] * len(group)
        part["meta/episodes/file_index"] = [target[1]] * len(group)
        out = staging / DEFAULT_EPISODES_PATH.format(chunk_index=target[0], file_index=target[1])
        out.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pydict(part, schema=schema), out, compression="snappy")
        target = update_chunk_file_indices(*target, chunks)
