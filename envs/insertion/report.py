"""What an insertion evaluation adds to its report: the partner's grip force through each rollout
(the interaction force of a disturbance) against the safe force, and the peak per rollout."""

from __future__ import annotations

import numpy as np

from .disturbances import SAFE_FORCE


def force_figure(groups: dict[str, list], columns: int = 3):
    """One panel per group (label -> rollout results with `info["force_trace"]`), `columns` to a
    row: the grip force after every control step, green for a success, red for a failure, the
    safe force dashed."""
    from mmhub.reports import plt

    columns = min(columns, len(groups))
    rows = -(-len(groups) // columns)
    figure, axes = plt.subplots(
        rows, columns, figsize=(4.2 * columns, 2.8 * rows), sharey=True, squeeze=False
    )
    for axis, (label, results) in zip(axes.flat, groups.items(), strict=False):
        for r in results:
            trace = np.asarray(r.info.get("force_trace", []))
            colour = "tab:green" if r.success else "tab:red"
            axis.plot(np.arange(len(trace)) / 20.0, trace, color=colour, alpha=0.6)
        axis.axhline(SAFE_FORCE, color="k", linestyle="--", linewidth=1)
        axis.set_title(label, fontsize=9)
        axis.set_xlabel("time (s)")
    for axis in axes.flat[len(groups) :]:
        axis.set_visible(False)
    for row in axes:
        row[0].set_ylabel("partner's grip force (N)")
    return figure


def peak_force_row(results: list) -> list:
    """[rollouts, force stops, mean peak force, largest peak force] of a group of rollouts."""
    peaks = np.array([r.info.get("peak_force", 0.0) for r in results])
    stops = sum(bool(r.info.get("force_stop")) for r in results)
    return [len(results), stops, float(peaks.mean()), float(peaks.max())]
