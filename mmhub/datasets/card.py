"""Dataset cards: a suite's template from `dataset_cards/<suite>.md`, filled with the dataset's numbers
(features, statistics, per-episode metadata counts), as `collect` writes it and `publish` uploads it."""

from __future__ import annotations

import importlib.resources
import string
from collections import Counter
from pathlib import Path
from typing import Any

from mmhub.datasets.format import lerobot_metadata, read_episode_info, read_suite_info, write_text_atomic
from mmhub.datasets.validation import dataset_info
from mmhub.schema import LEROBOT_DEFAULT_KEYS, VISUAL_DTYPES

SUMMARY_MAX_VALUES = 10  # episode metadata keys with more distinct values are not summarised
STATS_DIMS = 4  # dimensions of each statistic shown in the card


def render_card(root: str | Path, repo_id: str | None = None) -> str:
    """The dataset card of `root`: its suite's template filled with the dataset's numbers."""
    root = Path(root)
    suite = read_suite_info(root)["suite"]
    template = importlib.resources.files("mmhub.dataset_cards") / f"{suite}.md"
    if not template.is_file():
        raise FileNotFoundError(f"suite {suite!r} has no dataset card: add dataset_cards/{suite}.md")
    info = dataset_info(root)
    meta = lerobot_metadata(root)
    values = {
        "repo_id": repo_id or f"local/{root.name}",
        "suite": suite,
        "fps": info["fps"],
        "episodes": info["episodes"],
        "frames": info["frames"],
        "tasks": info["tasks"],
        "codebase_version": info["codebase_version"],
        "features_table": _features_table(meta.features),
        "stats_table": _stats_table(meta.features, meta.stats or {}),
        "episode_summary": _episode_summary(read_episode_info(root)),
    }
    try:
        return string.Template(template.read_text()).substitute(values)
    except (KeyError, ValueError) as error:  # a typo in a template must not publish a broken card
        raise ValueError(f"dataset_cards/{suite}.md: bad placeholder {error}") from error


def _features_table(features: dict[str, dict[str, Any]]) -> str:
    rows = ["| feature | dtype | shape | names |", "|---|---|---|---|"]
    for key, feature in features.items():
        names = ", ".join(map(str, feature.get("names") or []))
        rows.append(f"| `{key}` | {feature['dtype']} | {tuple(feature['shape'])} | {names} |")
    return "\n".join(rows)


def _summarise(values: Any) -> str:
    flat = [float(v) for v in _flatten(values)]
    shown = ", ".join(f"{v:.4g}" for v in flat[:STATS_DIMS])
    return shown + (f", … ({len(flat)} dims)" if len(flat) > STATS_DIMS else "")


def _flatten(values: Any) -> list[Any]:
    if hasattr(values, "tolist"):
        values = values.tolist()
    if isinstance(values, list | tuple):
        return [v for item in values for v in _flatten(item)]
    return [values]


def _stats_table(features: dict[str, dict[str, Any]], stats: dict[str, dict[str, Any]]) -> str:
    rows = ["| feature | mean | std | min | max |", "|---|---|---|---|---|"]
    for key, feature in features.items():
        # images are summarised by their videos; LeRobot's bookkeeping columns say nothing
        if feature["dtype"] in VISUAL_DTYPES or key in LEROBOT_DEFAULT_KEYS or key not in stats:
            continue
        cells = " | ".join(_summarise(stats[key][s]) for s in ("mean", "std", "min", "max"))
        rows.append(f"| `{key}` | {cells} |")
    return "\n".join(rows)


def _episode_summary(episodes: list[dict[str, Any]]) -> str:
    """Counts of each value of the categorical per-episode metadata (class, success, ...)."""
    lines = []
    for key in sorted({k for e in episodes for k in e} - {"episode_index", "suite"}):
        values = [e.get(key) for e in episodes]
        # numbers (seeds, amplitudes) are not categories; bools are
        if not all(isinstance(v, str | bool) for v in values):
            continue
        counts = Counter(str(v).lower() if isinstance(v, bool) else v for v in values)
        if len(counts) <= SUMMARY_MAX_VALUES:
            lines.append(f"- **{key}**: " + ", ".join(f"{v}: {n}" for v, n in sorted(counts.items())))
    return "\n".join(lines) if lines else "(no per-episode metadata)"


def write_card(root: Path) -> None:
    """The dataset card (`README.md`) in the dataset folder, as `mmhub publish` would upload it."""
    write_text_atomic(Path(root) / "README.md", render_card(root))
