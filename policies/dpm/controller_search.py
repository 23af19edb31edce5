"""Choosing the slip controller's settings by rollouts on tuning seeds, each `trials` trials per
condition (slip env options: an object, the dynamic variant) to one target.

- `closes` and `fit_run_on`: what the controller read at each close (velocity, pad force) and how
  far the object turned on after it, and the run-on law fitted to them;
- `search`: each candidate (a set of config overrides) rolled out, the least mean |offset| wins.

`mmhub train dpm` fits and checks its run-on law this way after training (`DPMPolicy.tune`);
scripts/eval_slip.py draws the lookahead curve with `search`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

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


def _rollout_jobs(function, jobs: list, workers: int | None, desc: str, progress: bool) -> list:
    """`function` over the jobs in worker processes (one per job at most), one torch thread each."""
    from mmhub.parallel import progress_map, single_thread_torch

    workers = workers or min(len(jobs), os.cpu_count() or 1)
    return progress_map(function, jobs, workers, desc, progress, initializer=single_thread_torch)


def _closes(job: tuple[str, dict[str, str], dict[str, Any], int, float]) -> list[dict[str, float]]:
    from mmhub.evaluation import TUNING_SEED, rollout
    from mmhub.policy import load_policy

    from .configuration_dpm import ANGLE, TACTILE

    run, overrides, condition, trials, target = job
    policy = load_policy(run, overrides)
    results = rollout(
        policy,
        "slip",
        trials,
        seed=TUNING_SEED,
        progress=False,
        target=target,
        record=(TACTILE, ANGLE),
        **condition,
    )
    points = []
    for result in results:
        closed_at = result.info.get("closed_at")
        if closed_at is None or not result.info.get("held"):
            continue  # never closed, or dropped: no run-on to measure
        policy.reset()  # replay the controller up to its close, for what it read there
        for tactile in result.trajectory[TACTILE][: closed_at + 1]:
            policy.select_action({TACTILE: tactile, "grip.loosened": np.float32(0), "goal.angle": target})
        run_on = result.info["angle"] - float(result.trajectory[ANGLE][closed_at][0])
        points.append({**condition, **policy.last_reading, "run_on": run_on})
    return points


def closes(
    run: str | Path,
    conditions: list[dict[str, Any]],
    trials: int,
    target: float,
    overrides: dict[str, str] | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Every close of `trials` rollouts per condition (the run with `overrides`): the condition,
    the velocity (deg/s) and pad force (N) the controller read when it closed, and how far (deg) the
    object turned on after it."""
    jobs = [(str(run), overrides or {}, condition, trials, target) for condition in conditions]
    found = _rollout_jobs(_closes, jobs, workers, "run-on closes", progress)
    return [point for points in found for point in points]


MIN_RUN_ON = 0.1  # deg: a run-on measured below this is taken as this (its log is fitted)
MIN_FORCE_SPREAD = 0.1  # the closes' spread of log pad force below which its exponent is kept


def fit_run_on(points: list[dict[str, float]], velocity_exponent: float, force_exponent: float) -> dict:
    """Least squares in logs of run-on = R (v / 200)^velocity_exponent (f / 10)^e over the closes:
    R and e, with the fit's RMS error in log run-on. Where the closes' pad forces barely differ, e
    stays `force_exponent`; with no closes, R = 0 (the law is not modelled)."""
    from .configuration_dpm import MIN_PAD_FORCE, REFERENCE_FORCE, REFERENCE_SPEED

    usable = [p for p in points if p["velocity"] > 0]
    if not usable:
        return {"run_on": 0.0, "run_on_force_exponent": force_exponent, "closes": 0, "rms_log_error": None}
    speed = np.log([p["velocity"] / REFERENCE_SPEED for p in usable])
    force = np.log([max(p["pad_force"], MIN_PAD_FORCE) / REFERENCE_FORCE for p in usable])
    residual = np.log([max(p["run_on"], MIN_RUN_ON) for p in usable]) - velocity_exponent * speed
    if np.ptp(force) >= MIN_FORCE_SPREAD:
        (log_run_on, force_exponent), *_ = np.linalg.lstsq(
            np.stack([np.ones_like(force), force], 1), residual, rcond=None
        )
    else:
        log_run_on = float(np.mean(residual - force_exponent * force))
    error = residual - log_run_on - force_exponent * force
    return {
        "run_on": float(np.exp(log_run_on)),
        "run_on_force_exponent": float(force_exponent),
        "closes": len(usable),
        "rms_log_error": float(np.sqrt(np.mean(error**2))),
    }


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

    jobs = [(str(run), c, condition, trials, target) for c in candidates for condition in conditions]
    offsets = _rollout_jobs(_trials, jobs, workers, "controller search", progress)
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
