"""What an insertion evaluation adds to its report: the partner's grip force through each rollout
(the interaction force of a disturbance) against the safe force, and the peak per rollout."""

from __future__ import annotations

import numpy as np

from .disturbances import SAFE_FORCE


def force_figure(groups: dict[str, list]):
    """One panel per group (label -> rollout results with `info["force_trace"]`): the grip force
    after every control step, green for a success, red for a failure, the safe force dashed."""
    from mmhub.reports import plt

    figure, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups), 3.2), sharey=True, squeeze=False)
    for axis, (label, results) in zip(axes[0], groups.items(), strict=True):
        for r in results:
            trace = np.asarray(r.info.get("force_trace", []))
            axis.plot(
                np.arange(len(trace)) / 20.0, trace, color="tab:green" if r.success else "tab:red", alpha=0.6
            )
        axis.axhline(SAFE_FORCE, color="k", linestyle="--", linewidth=1)
        axis.set_title(label, fontsize=9)
        axis.set_xlabel("time (s)")
    axes[0, 0].set_ylabel("partner's grip force (N)")
    return figure


def peak_force_row(results: list) -> list:
    """[rollouts, force stops, mean peak force, largest peak force] of a group of rollouts."""
    peaks = np.array([r.info.get("peak_force", 0.0) for r in results])
    stops = sum(bool(r.info.get("force_stop")) for r in results)
    return [len(results), stops, float(peaks.mean()), float(peaks.max())]
