"""`mmhub info` and `mmhub validate`: what a dataset holds, and whether it is intact.

`validate_dataset` checks everything a reader needs (metadata, mmhub's episode records, every data
file stock LeRobot reads, every referenced video, statistics for every feature); `check_dataset` is
the same verdict as an exception, which the loaders raise, so they refuse what `validate` refuses.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from mmhub.datasets.format import (
    EPISODES_DIR,
    INFO,
    STATS,
    DatasetError,
    data_files,
    episode_index_files,
    lerobot_metadata,
    local_dataset,
    previous_dir,
    read_episode_info,
    read_json,
    read_suite_info,
    video_file,
    write_json_atomic,
)
from mmhub.schema import LEROBOT_DEFAULT_KEYS, VISUAL_DTYPES

STATISTICS = ("mean", "std", "min", "max")  # what a family's normalizer may read


def dataset_info(root: str | Path) -> dict[str, Any]:
    """What a local dataset holds: suite, fps, counts and features."""
    root = local_dataset(Path(root))
    meta = lerobot_metadata(root)
    suite = read_suite_info(root)
    episodes = read_episode_info(root)
    return {
        "root": str(root),
        "suite": suite["suite"],
        "fps": meta.fps,
        "robot_type": meta.robot_type,
        "episodes": meta.total_episodes,
        "frames": meta.total_frames,
        "tasks": meta.total_tasks,
        "codebase_version": meta.info.get("codebase_version"),
        "features": {k: {"dtype": v["dtype"], "shape": list(v["shape"])} for k, v in meta.features.items()},
        "episode_metadata_keys": sorted(episodes[0]) if episodes else [],
    }


def format_info(info: dict[str, Any]) -> str:
    lines = [
        f"{info['root']}  (suite {info['suite']}, LeRobot {info['codebase_version']})",
        f"  fps {info['fps']}, {info['episodes']} episodes, {info['frames']} frames, {info['tasks']} tasks",
        "  features:",
    ]
    width = max(len(k) for k in info["features"])
    for key, feature in info["features"].items():
        lines.append(f"    {key:<{width}}  {feature['dtype']:<8} {tuple(feature['shape'])}")
    return "\n".join(lines)


def validate_dataset(root: str | Path) -> list[str]:
    """Every problem found, as sentences naming what and where; empty when the dataset is intact."""
    return _validate(Path(root))[0]


def check_dataset(root: Path):
    """LeRobot's metadata of a dataset that validates; otherwise a DatasetError listing every problem."""
    problems, meta = _validate(Path(root))
    if problems:
        raise DatasetError(
            f"{root} is damaged (`mmhub validate` lists the same):\n  " + "\n  ".join(problems)
        )
    return meta


def _validate(root: Path) -> tuple[list[str], Any]:
    if not root.exists() and previous_dir(root).exists():
        return [
            f"{root} is missing while {previous_dir(root).name} holds its last version (a commit stopped "
            "between its two renames); `mmhub validate --repair` puts it back"
        ], None
    if not root.exists():
        return [f"{root} does not exist"], None
    try:
        local_dataset(root)
        meta = lerobot_metadata(root)
        suite = read_suite_info(root)["suite"]
        recorded = read_episode_info(root)
    except DatasetError as error:
        return [str(error)], None
    return _problems(root, meta, suite, recorded), meta


def _problems(root: Path, meta, suite: str, recorded: list[dict[str, Any]]) -> list[str]:
    import pyarrow.parquet as pq

    problems: list[str] = []
    episodes = meta.episodes
    if meta.total_episodes != len(episodes) or len(recorded) != len(episodes):
        problems.append(
            f"{root}: info.json says {meta.total_episodes} episodes, meta/episodes has "
            f"{len(episodes)}, mmhub episode metadata has {len(recorded)}"
        )
    if list(episodes["episode_index"]) != list(range(len(episodes))):
        problems.append(f"{root}: meta/episodes does not number its episodes 0..{len(episodes) - 1}")
    others = sorted({e.get("suite") for e in recorded} - {suite}, key=str)
    if others:
        problems.append(f"{root}: episode metadata names suites {others}, meta/mmhub.json says {suite!r}")
    frames, counted = 0, True
    referenced = data_files(root, meta)
    for path in referenced:
        try:
            frames += pq.ParquetFile(path).metadata.num_rows
        except FileNotFoundError:
            problems.append(f"{path}: unreadable parquet (the data file is missing)")
            counted = False
        except Exception as error:
            problems.append(f"{path}: unreadable parquet ({error})")
            counted = False
    for path in sorted(set((root / "data").glob("*/*.parquet")) - set(referenced)):
        problems.append(f"{path}: a data file no episode refers to (stock LeRobot reads it too)")
    if counted and frames != meta.total_frames:
        problems.append(f"{root}: data files hold {frames} frames, info.json says {meta.total_frames}")
    for ep in episodes:
        length = ep["dataset_to_index"] - ep["dataset_from_index"]
        if length != ep["length"]:
            problems.append(
                f"{root}: episode {ep['episode_index']} spans {length} frames, length says {ep['length']}"
            )
        for key in meta.video_keys:
            path = video_file(root, meta, ep, key)
            if not path.exists():
                problems.append(f"{path}: missing video of episode {ep['episode_index']} ({key})")
    problems += stats_problems(root, meta.features, meta.stats)
    from mmhub.registry import SUITES

    if suite in SUITES.names():  # a suite this installation lacks is checked as plain LeRobot
        from mmhub.collect import dataset_schema

        schema = dataset_schema(SUITES.get(suite)(), read_suite_info(root).get("collect", {}))
        for key, feature in schema.lerobot_features().items():
            stored = meta.features.get(key)
            if (
                stored is None
                or stored["dtype"] != feature["dtype"]
                or tuple(stored["shape"]) != feature["shape"]
            ):
                problems.append(
                    f"{root}: feature {key} is {stored}, the {schema.suite} schema says {feature}"
                )
    return problems


def stats_problems(root: Path, features: dict[str, dict], stats: dict | None) -> list[str]:
    """What is missing from the statistics a family normalizes with: mean, std, min and max of every
    feature, finite and of the feature's size (images: per channel)."""
    if stats is None:
        return [
            f"{root / STATS} is missing: no normalization statistics "
            "(`mmhub validate --repair` recomputes them from the per-episode statistics)"
        ]
    problems = []
    for key, feature in features.items():
        if key in LEROBOT_DEFAULT_KEYS:
            continue
        entry = stats.get(key)
        missing = [s for s in STATISTICS if not isinstance(entry, dict) or s not in entry]
        if missing:
            problems.append(f"{root / STATS}: no {'/'.join(missing)} for {key!r}")
            continue
        size = 3 if feature["dtype"] in VISUAL_DTYPES else math.prod(feature["shape"])
        for name in STATISTICS:
            try:
                values = np.asarray(entry[name], dtype=np.float64)
            except (TypeError, ValueError):
                values = np.asarray([np.nan])
            if values.size != size or not np.all(np.isfinite(values)):
                problems.append(
                    f"{root / STATS}: {key!r} {name} has {values.size} values ({size} expected) "
                    "or non-finite ones"
                )
                break
    if problems:
        problems[-1] += " (`mmhub validate --repair` recomputes them from the per-episode statistics)"
    return problems


def repair_stats(root: Path) -> bool:
    """Rewrite `meta/stats.json` from the per-episode statistics LeRobot keeps in `meta/episodes`
    when it is missing, unreadable or incomplete; True if it was rewritten."""
    import pyarrow.parquet as pq
    from lerobot.datasets.compute_stats import aggregate_stats
    from lerobot.datasets.utils import cast_stats_to_numpy, serialize_dict, unflatten_dict

    root = Path(root)
    if not (root / INFO).exists():
        return False
    info = read_json(root / INFO)
    try:
        current = cast_stats_to_numpy(read_json(root / STATS))
    except Exception:  # missing, not JSON, or not a table of statistics
        current = None
    features = info["features"]
    if current is not None and not stats_problems(root, features, current):
        return False
    per_episode = []
    for path in episode_index_files(root):
        table = pq.read_table(path)
        table = table.select([c for c in table.column_names if c.startswith("stats/")])
        for row in table.to_pylist():
            flat = {k.removeprefix("stats/"): np.asarray(v) for k, v in row.items() if v is not None}
            per_episode.append(unflatten_dict(flat))
    if not per_episode:
        raise DatasetError(f"{root}: {EPISODES_DIR} holds no per-episode statistics to rebuild {STATS} from")
    write_json_atomic(root / STATS, serialize_dict(aggregate_stats(per_episode)))
    return True
