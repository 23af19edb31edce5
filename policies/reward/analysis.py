"""How well rewards separate matching from non-matching (trajectory, sentence) pairs: per-behaviour
statistics, the AUROC, the research's Table 6.1 row shape, and the violins of its Fig. 6.3; per
aspect of a counterfactual description (tabletop: quantity, shape, picking, action), Fig. 6.5."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mmhub.evaluation import auroc
from mmhub.reports import Report, Table


def _stats(values: np.ndarray) -> tuple[float, float]:
    return (float(values.mean()), float(values.std())) if len(values) else (float("nan"), float("nan"))


def separation_metrics(scores: dict[str, Any], names: list[str]) -> dict[str, float]:
    """From `behaviour_scores`: per behaviour the mean and std of matching and non-matching rewards,
    their separation (matching mean minus non-matching mean, in non-matching stds), the AUROC of
    reward as a detector of a match, and `described_<b>_vs_<c>` (the Table 6.1 cells)."""
    rewards, behaviour, classes = scores["rewards"], scores["behaviour"], scores["classes"]
    matching = behaviour[:, None] == np.asarray(classes)[None, :]
    out: dict[str, float] = {
        "episodes": float(len(behaviour)),
        "auroc": auroc(rewards.ravel(), matching.ravel()),
    }
    for column, c in enumerate(classes):
        name = names[c] if c < len(names) else str(c)
        match, other = _stats(rewards[behaviour == c, column]), _stats(rewards[behaviour != c, column])
        out[f"{name}_matching_mean"], out[f"{name}_matching_std"] = match
        out[f"{name}_nonmatching_mean"], out[f"{name}_nonmatching_std"] = other
        out[f"{name}_separation_std"] = (match[0] - other[0]) / max(other[1], 1e-9)
        for executed in classes:
            mean, std = _stats(rewards[behaviour == executed, column])
            label = names[executed] if executed < len(names) else str(executed)
            out[f"described_{name}_vs_{label}_mean"], out[f"described_{name}_vs_{label}_std"] = mean, std
    return out


def separation_table(scores: dict[str, Any], names: list[str], where: str) -> Table:
    metrics = separation_metrics(scores, names)
    rows = []
    for c in scores["classes"]:
        name = names[c] if c < len(names) else str(c)
        rows.append(
            [
                name,
                f"{metrics[f'{name}_matching_mean']:.2f} ± {metrics[f'{name}_matching_std']:.2f}",
                f"{metrics[f'{name}_nonmatching_mean']:.2f} ± {metrics[f'{name}_nonmatching_std']:.2f}",
                f"{metrics[f'{name}_separation_std']:.1f}",
            ]
        )
    return Table(
        f"Reward for matching vs non-matching descriptions ({where}; AUROC {metrics['auroc']:.3f})",
        ["described behaviour", "matching trajectories", "other trajectories", "separation (std)"],
        rows,
    )


def aspect_metrics(scores: dict[str, np.ndarray]) -> dict[str, float]:
    """From `aspect_scores` ({aspect: (episodes, 2) rewards of the matching and the non-matching
    description}): per aspect the means and stds, the separation in non-matching stds, the AUROC,
    and the pair accuracy (the matching description scores higher on the same episode); `auroc`
    over every pair of every aspect."""
    out: dict[str, float] = {}
    for aspect, rewards in scores.items():
        match, other = _stats(rewards[:, 0]), _stats(rewards[:, 1])
        out[f"{aspect}_episodes"] = float(len(rewards))
        out[f"{aspect}_matching_mean"], out[f"{aspect}_matching_std"] = match
        out[f"{aspect}_nonmatching_mean"], out[f"{aspect}_nonmatching_std"] = other
        out[f"{aspect}_separation_std"] = (match[0] - other[0]) / max(other[1], 1e-9)
        out[f"{aspect}_auroc"] = auroc(rewards.ravel(), np.tile([True, False], len(rewards)))
        out[f"{aspect}_pair_accuracy"] = float((rewards[:, 0] > rewards[:, 1]).mean())
    every = np.concatenate(list(scores.values()))
    out["auroc"] = auroc(every.ravel(), np.tile([True, False], len(every)))
    return out


def aspect_table(scores: dict[str, np.ndarray], where: str) -> Table:
    metrics = aspect_metrics(scores)
    rows = [
        [
            aspect,
            f"{int(metrics[f'{aspect}_episodes'])}",
            f"{metrics[f'{aspect}_matching_mean']:.2f} ± {metrics[f'{aspect}_matching_std']:.2f}",
            f"{metrics[f'{aspect}_nonmatching_mean']:.2f} ± {metrics[f'{aspect}_nonmatching_std']:.2f}",
            f"{metrics[f'{aspect}_separation_std']:.1f}",
            f"{metrics[f'{aspect}_auroc']:.3f}",
            f"{metrics[f'{aspect}_pair_accuracy']:.0%}",
        ]
        for aspect in scores
    ]
    return Table(
        f"Reward for matching vs counterfactual descriptions that differ in one aspect ({where})",
        ["aspect", "episodes", "matching", "non-matching", "separation (std)", "AUROC", "matching higher"],
        rows,
    )


def aspect_groups(scores: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Per aspect: the rewards of the matching and of the non-matching description (Fig. 6.5)."""
    return [(aspect, rewards[:, 0], rewards[:, 1]) for aspect, rewards in scores.items()]


def behaviour_groups(scores: dict[str, Any], names: list[str]) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Per executed behaviour: the rewards of its own description and of the others' (Fig. 6.3)."""
    rewards, behaviour, classes = scores["rewards"], scores["behaviour"], scores["classes"]
    groups = []
    for k, c in enumerate(classes):
        rows = behaviour == c
        if rows.any():
            label = names[c] if c < len(names) else str(c)
            groups.append((label, rewards[rows][:, k], np.delete(rewards[rows], k, axis=1).ravel()))
    return groups


def violin_figure(
    report: Report,
    out: Path,
    groups: list[tuple[str, np.ndarray, np.ndarray]],
    file: str,
    title: str = "",
    xlabel: str = "executed behaviour",
) -> None:
    """Per group (label, matching rewards, non-matching rewards) a green and an orange violin: Fig. 6.3
    per executed behaviour, Fig. 6.5 per aspect."""
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 3.5))
    for k, (_, own, others) in enumerate(groups):
        for values, offset, colour in ((own, -0.2, "tab:green"), (others, 0.2, "tab:orange")):
            parts = axis.violinplot([values], positions=[k + offset], widths=0.35, showmeans=True)
            for body in parts["bodies"]:
                body.set_facecolor(colour)
                body.set_alpha(0.6)
            for lines in ("cmeans", "cmins", "cmaxes", "cbars"):
                parts[lines].set_color(colour)
    axis.set_xticks(range(len(groups)), [label for label, _, _ in groups])
    axis.set_xlabel(xlabel)
    axis.set_ylabel("reward")
    axis.set_title("green: matching description, orange: non-matching", fontsize=10)
    report.add_figure(
        out, file, title or "Reward of matching (green) vs non-matching (orange) descriptions", figure
    )
