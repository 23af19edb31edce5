"""The research's Table 4.1/4.3 columns from tabletop rollouts, for any acting family (and the expert).

Each rollout brings its env options (`subtask`) and the env's final info. Pick, Pour and Seq are
success rates of the three kinds of rollout; Dtc is the share of sub-tasks that went for the right
object (a pick that closed nearest the target cup, a pour whose first ball fell nearest the target
bowl); PIn the mean fraction of poured balls inside the target bowl; QDif the share of pours that
delivered the amount asked for; Dst the mean distance (cm) of the tcp to the target when the gripper
closed (pick) or, horizontally, to the target bowl's centre when the first ball fell (pour, sequence),
over the sub-tasks that got that far. Pour success is also broken down by the features the instruction
needed to name the bowl (the research's error statistics: None, C, S, F, C+S, ...).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

COLUMNS = ("Pick", "Pour", "Seq", "Dtc", "PIn", "QDif", "Dst")
FEATURE_COLUMNS = ("None", "C", "S", "F", "C+S", "C+F", "S+F", "C+S+F")


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if values else None


def task_scores(rollouts: Iterable[tuple[str, bool, dict[str, Any]]]) -> dict[str, Any]:
    """`rollouts`: (subtask, success, final info) each. Columns with no rollout behind them are None."""
    success: dict[str, list[float]] = {"pick": [], "pour": [], "sequence": []}
    detected, in_target, quantity, distance = [], [], [], []
    by_features: dict[str, list[float]] = {}
    for subtask, ok, info in rollouts:
        success[subtask].append(float(ok))
        if subtask in ("pick", "sequence"):
            detected.append(float(info.get("nearest_at_close") == info["cup"]))
        if info.get("phase") == "pour":
            detected.append(float(info.get("first_drop_bowl") == info["target"]))
            in_target.append(float(info["fraction_in_target"]))
            quantity.append(float(info["amount_delivered"] == info["amount"]))
        if info.get("target_distance") is not None:
            distance.append(100.0 * float(info["target_distance"]))
        if subtask == "pour":
            by_features.setdefault(info["features"], []).append(float(ok))
    return {
        "Pick": _mean(success["pick"]),
        "Pour": _mean(success["pour"]),
        "Seq": _mean(success["sequence"]),
        "Dtc": _mean(detected),
        "PIn": _mean(in_target),
        "QDif": _mean(quantity),
        "Dst": _mean(distance),
        "counts": {k: len(v) for k, v in success.items()},
        "pour_by_features": {k: (_mean(v), len(v)) for k, v in by_features.items()},
    }


def table_row(scores: dict[str, Any]) -> list[str]:
    return ["-" if scores[c] is None else f"{scores[c]:.2f}" for c in COLUMNS]


def feature_row(scores: dict[str, Any]) -> list[str]:
    cells = []
    for column in FEATURE_COLUMNS:
        rate, count = scores["pour_by_features"].get(column, (None, 0))
        cells.append("-" if rate is None else f"{rate:.2f} ({count})")
    return cells
