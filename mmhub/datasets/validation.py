"""`mmhub info` and `mmhub validate`: what a dataset holds, and whether it is intact."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mmhub.datasets.format import (
    JOURNAL,
    data_files,
    interrupted_write,
    lerobot_metadata,
    local_dataset,
    read_episode_info,
    read_suite_info,
    video_file,
)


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
    import pyarrow.parquet as pq

    root = Path(root)
    if not root.exists():
        return [f"{root} does not exist"]
    if interrupted_write(root) == "partial":
        episode = json.loads((root / JOURNAL).read_text()).get("episode_index")
        return [
            f"{root}: the recording stopped while writing episode {episode}; "
            "`mmhub validate --repair` rolls it back (earlier episodes are intact)"
        ]
    problems: list[str] = []
    try:
        meta = lerobot_metadata(root)
        suite = read_suite_info(root)
    except Exception as error:  # any failure to read metadata makes the dataset unusable
        return [f"{root}: metadata cannot be read: {type(error).__name__}: {error}"]
    episodes = meta.episodes
    recorded = read_episode_info(root)
    if meta.total_episodes != len(episodes) or len(recorded) != len(episodes):
        problems.append(
            f"{root}: info.json says {meta.total_episodes} episodes, meta/episodes has "
            f"{len(episodes)}, mmhub episode metadata has {len(recorded)}"
        )
    frames = 0
    for path in data_files(root, meta):
        try:
            frames += pq.ParquetFile(path).metadata.num_rows
        except Exception as error:
            problems.append(f"{path}: unreadable parquet ({error})")
    if frames != meta.total_frames:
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
    from mmhub.registry import SUITES

    if suite["suite"] in SUITES.names():  # a suite this installation lacks is checked as plain LeRobot
        schema = SUITES.get(suite["suite"])().schema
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
