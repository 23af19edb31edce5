"""Benchmark: files, stock LeRobot open time and fast-loader start-up before and after compaction.

For each size, a mountaincar dataset in the recorder's one-file-per-episode layout is laid out,
measured, compacted with `mmhub.datasets.compaction.compact` and measured again in the same
process; ratios are before / after. A pool of simulated episodes is written once by LeRobot's own
writer (file size limits set so low that every episode starts new files, then set back to
LeRobot's defaults), and the dataset's episode i is pool episode i % pool with its indices
renumbered: the layout, not the contents, is what is measured.

    .venv/bin/python scripts/bench_compaction.py [--sizes 100 1000 5000] [--pool 20]
    .venv/bin/python scripts/bench_compaction.py --smoke   # 6 episodes: seconds
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")
# a cache of its own: stock LeRobot's first open of a dataset converts it into a `datasets` Arrow
# cache, and every size is measured cold (new files miss it); it is deleted at exit
HF_CACHE = tempfile.TemporaryDirectory(prefix="bench_compaction_hf_")
os.environ["HF_DATASETS_CACHE"] = HF_CACHE.name

import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from mmhub.collect import episode_seed  # noqa: E402
from mmhub.datasets import FrameTable, open_lerobot  # noqa: E402
from mmhub.datasets import recorder as recorder_module  # noqa: E402
from mmhub.datasets.compaction import compact, count_files  # noqa: E402
from mmhub.datasets.format import EPISODE_INFO, SUITE_INFO  # noqa: E402
from mmhub.datasets.recorder import DEFAULT_VCODEC, DatasetRecorder, _scalars_as_scalars  # noqa: E402
from mmhub.datasets.validation import validate_dataset  # noqa: E402
from mmhub.registry import SUITES  # noqa: E402

TINY_MB = 1e-6  # every episode's data, video and episode-index rows start a file of their own
LOADER_BATCHES = 20  # batches a torch DataLoader draws from stock LeRobot on each layout


def write_pool(root: Path, suite, pool: list) -> None:
    """The pool's episodes written by LeRobot's own writer, one data, video and index file each."""
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.datasets.utils import DEFAULT_DATA_FILE_SIZE_IN_MB, DEFAULT_VIDEO_FILE_SIZE_IN_MB

    schema = suite.schema
    dataset = LeRobotDataset.create(
        repo_id=f"local/{root.name}",
        fps=schema.fps,
        features=schema.lerobot_features(),
        root=root,
        robot_type=schema.robot_type,
        use_videos=True,
        vcodec=DEFAULT_VCODEC,
        metadata_buffer_size=1,
    )
    dataset.meta.update_chunk_settings(data_files_size_in_mb=TINY_MB, video_files_size_in_mb=TINY_MB)
    datasets.disable_progress_bars()
    for index, episode in enumerate(tqdm(pool, desc="write the pool", unit="ep", leave=False)):
        for i, frame in enumerate(episode.frames):
            dataset.add_frame(schema.validate_frame(frame, f"episode {index}, frame {i}"))
        _scalars_as_scalars(dataset.episode_buffer, dataset.features)
        dataset.save_episode(parallel_encoding=False)
    dataset.finalize()
    dataset.meta.update_chunk_settings(
        data_files_size_in_mb=DEFAULT_DATA_FILE_SIZE_IN_MB,
        video_files_size_in_mb=DEFAULT_VIDEO_FILE_SIZE_IN_MB,
    )


def per_episode_dataset(root: Path, pool_root: Path, suite, pool: list, episodes: int) -> None:
    """`episodes` episodes as an mmhub dataset with one data, video and index file each, the layout
    the recorder commits: episode i is pool episode i % len(pool) with its episode and frame
    indices renumbered (LeRobot's writer costs ~2 s per episode; 5,000 would take 3 hours)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.datasets.utils import DEFAULT_EPISODES_PATH

    meta = LeRobotDatasetMetadata("local/pool", root=pool_root)
    rows = [
        pq.read_table(pool_root / DEFAULT_EPISODES_PATH.format(chunk_index=0, file_index=i))
        for i in range(len(pool))
    ]
    info = json.loads((pool_root / "meta" / "info.json").read_text())
    (root / "meta").mkdir(parents=True)
    for name in ("tasks.parquet", "stats.json"):
        (root / "meta" / name).write_bytes((pool_root / "meta" / name).read_bytes())
    first, records = 0, []
    for index in tqdm(range(episodes), desc=f"lay out {episodes} per-episode", unit="ep", leave=False):
        source = index % len(pool)
        chunk, file = divmod(index, info["chunks_size"])
        data = pq.read_table(pool_root / meta.data_path.format(chunk_index=0, file_index=source))
        length = data.num_rows
        data = data.set_column(
            data.schema.get_field_index("index"), "index", pa.array(range(first, first + length), pa.int64())
        )
        data = data.set_column(
            data.schema.get_field_index("episode_index"),
            "episode_index",
            pa.array([index] * length, pa.int64()),
        )
        _write(root / meta.data_path.format(chunk_index=chunk, file_index=file), data)
        for key in meta.video_keys:
            target = root / meta.video_path.format(video_key=key, chunk_index=chunk, file_index=file)
            target.parent.mkdir(parents=True, exist_ok=True)
            os.link(
                pool_root / meta.video_path.format(video_key=key, chunk_index=0, file_index=source), target
            )
        row = rows[source].to_pylist()[0]
        row.update({"episode_index": index, "dataset_from_index": first, "dataset_to_index": first + length})
        for prefix in ["data", "meta/episodes", *(f"videos/{k}" for k in meta.video_keys)]:
            row[f"{prefix}/chunk_index"], row[f"{prefix}/file_index"] = chunk, file
        table = pa.Table.from_pylist([row], schema=rows[source].schema)
        _write(root / DEFAULT_EPISODES_PATH.format(chunk_index=chunk, file_index=file), table)
        records.append({"episode_index": index, "suite": suite.schema.suite, **pool[source].metadata})
        first += length
    info.update(total_episodes=episodes, total_frames=first, splits={"train": f"0:{episodes}"})
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    (root / SUITE_INFO).write_text(json.dumps({"suite": suite.schema.suite, "schema_version": 1}))
    (root / EPISODE_INFO).write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in records))


def _write(path: Path, table) -> None:
    import pyarrow.parquet as pq

    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path, compression="snappy")


def measure(root: Path, suite, extra_episode) -> dict[str, float]:
    """Files, stock open (cold: new files miss the `datasets` cache), fast-loader start-up, DataLoader batches
    and the time the recorder takes to append one episode."""
    start = time.perf_counter()
    stock = open_lerobot(root)
    opened = time.perf_counter() - start
    start = time.perf_counter()
    loader = torch.utils.data.DataLoader(stock, batch_size=32, shuffle=True)
    for _, _batch in zip(range(LOADER_BATCHES), loader, strict=False):
        pass
    iterated = time.perf_counter() - start
    start = time.perf_counter()
    FrameTable(root)
    table = time.perf_counter() - start
    files = count_files(root)
    start = time.perf_counter()
    DatasetRecorder(root, suite.schema, resume=True).append(extra_episode)
    append = time.perf_counter() - start
    return {"files": files, "open": opened, "loader": iterated, "table": table, "append": append}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 5000])
    parser.add_argument("--pool", type=int, default=20, help="distinct simulated episodes")
    parser.add_argument("--smoke", action="store_true", help="one dataset of 6 episodes")
    args = parser.parse_args()
    if args.smoke:
        args.sizes, args.pool = [6], 3
    recorder_module.COMPACT_AFTER_FILES = 10**9  # measure the layouts as they are
    suite = SUITES.get("mountaincar")()
    pool = [suite.record_episode(episode_seed(0, i)) for i in range(args.pool + 1)]
    extra = pool.pop()
    torch.set_num_threads(1)
    print(
        f"{'episodes':>8s} {'layout':>12s} {'files':>6s} {'stock open':>11s} {'20 batches':>11s} "
        f"{'fast start':>11s} {'append 1':>9s} {'compact':>8s}"
    )
    pool_folder = tempfile.TemporaryDirectory()
    pool_root = Path(pool_folder.name) / "pool"
    write_pool(pool_root, suite, pool)
    for size in args.sizes:
        with tempfile.TemporaryDirectory() as tmp:
            root = Path(tmp) / f"mountaincar_{size}"
            per_episode_dataset(root, pool_root, suite, pool, size)
            problems = validate_dataset(root)  # what is measured is a dataset mmhub accepts
            if problems:
                raise SystemExit(f"the laid-out dataset does not validate: {problems[:3]}")
            before = measure(root, suite, extra)
            start = time.perf_counter()
            compact(root)
            took = time.perf_counter() - start
            after = measure(root, suite, extra)
        for name, row, extra_cell in (("per-episode", before, ""), ("compacted", after, f"{took:7.1f}s")):
            print(
                f"{size:8d} {name:>12s} {row['files']:6d} {row['open']:10.2f}s {row['loader']:10.2f}s "
                f"{row['table']:10.2f}s {row['append']:8.2f}s {extra_cell:>8s}"
            )
        ratios = {k: before[k] / after[k] for k in ("files", "open", "loader", "table", "append")}
        print(f"{size:8d} {'ratio':>12s} " + " ".join(f"{k} {v:.1f}x" for k, v in ratios.items()), flush=True)


if __name__ == "__main__":
    main()
