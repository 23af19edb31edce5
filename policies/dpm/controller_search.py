"""Choosing the slip controller's settings by rollouts: each candidate (a set of config overrides)
runs `trials` trials per condition (slip env options: an object, the dynamic variant) to one
target on tuning seeds, and the least mean |offset| wins.

`mmhub train dpm` searches `braking` this way after training (`DPMPolicy.tune`);
scripts/eval_slip.py draws the lookahead curve with it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

TARGET_KEY = "mean_abs_offset_deg"  # what the search minimizes


def _trials(job: tuple[str, dict[str, str], dict[str, Any], int, float]) -> list[float]:
    from mmhub.evaluation import TUNING_SEED, rollout

    run, overrides, condition, trials, target = job
    results = rollout(
        run,
        "slip",
        trials,
        seed=TUNING_SEED,  # the search never sees the seeds reported numbers come from
        progress=False,
        overrides=overrides,
        target=target,
        **condition,
    )
    return [r.info["angle"] - target for r in results]


def search(
    run: str | Path,
    candidates: list[dict[str, str]],
    conditions: list[dict[str, Any]],
    trials: int,
    target: float,
    workers: int | None = None,
    progress: bool = True,
) -> tuple[int, list[dict[str, Any]]]:
    """Every candidate's outcome (its overrides, trials, mean offset, mean |offset|, share within
    the suite's tolerance) and the index of the best one."""
    from mmhub.envs.slip.suite import TOLERANCE

    from mmhub.parallel import progress_map, single_thread_torch

    jobs = [(str(run), c, condition, trials, target) for c in candidates for condition in conditions]
    offsets = progress_map(
        _trials,
        jobs,
        workers or min(len(jobs), os.cpu_count() or 1),
        "controller search",
        progress,
        initializer=single_thread_torch,
    )
    curve = []
    for i, candidate in enumerate(candidates):
        mine = [o for runs in offsets[i * len(conditions) : (i + 1) * len(conditions)] for o in runs]
        curve.append(
            {
                **candidate,
                "trials": len(mine),
                "mean_offset_deg": sum(mine) / len(mine),
                TARGET_KEY: sum(abs(o) for o in mine) / len(mine),
                "within_tolerance": sum(abs(o) <= TOLERANCE for o in mine) / len(mine),
            }
        )
    best = min(range(len(curve)), key=lambda i: curve[i][TARGET_KEY])
    return best, curve
