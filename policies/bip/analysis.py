"""Analyses of a fitted BIP in the insertion suite, as the research's Table 3.1 study reports them:
the estimated phase under disturbances (temporal conditioning), the predicted bracket paths with and
without a peg-top contact in the wrenches (spatial conditioning), and the cost of one filter update
against the dense-covariance reference.

Each function takes a loaded policy (`mmhub.policy.load_policy(run)`) and uses only its public
interface; the environment comes from the suite registry, so nothing here imports a suite by name.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from mmhub.datasets import FrameTable
from mmhub.evaluation import EVAL_SEED
from mmhub.registry import SUITES
from mmhub.suite import SuiteEnv

from .modeling_bip import BIPPolicy

SUITE = "insertion"  # the hooks used here (disturb, offset_readings) are the insertion env's
LEFT_FZ, RIGHT_FZ = 2, 8  # the wrists' normal forces in `observation.wrench` (sensor frames)


def _make_env(**options) -> SuiteEnv:
    return SUITES.get(SUITE)().make_env(**options)


def phase_runs(
    policy: BIPPolicy, disturbances: dict[str, str], steps: int = 450, seed: int = EVAL_SEED
) -> dict[str, list[float]]:
    """The estimated phase after every control step of one rollout from `seed` (varied start) per
    disturbance (label -> KIND@STEP:DURATION, "" for none). A rollout stops at success, at a force
    stop (the robots pushed through the partner) or after `steps`."""
    traces = {}
    for label, spec in disturbances.items():
        env = _make_env(variation=True, disturb=spec)
        try:
            obs = env.reset(seed)
            policy.reset()
            phases = []
            for _ in range(steps):
                result = env.step(policy.select_action(obs))
                obs = result.observation
                phases.append(float(policy.filter.phase.mean()))
                if result.done:
                    break
        finally:
            env.close()
        traces[label] = phases
    return traces


def contact_wrench(root: str | Path) -> np.ndarray:
    """The wrench (12, sensor frames) of the frame with the hardest peg-top contact in a recorded
    insertion dataset: the largest |left fz + right fz|."""
    wrench = FrameTable(root, keys=["observation.wrench"]).columns["observation.wrench"].numpy()
    return wrench[np.argmax(np.abs(wrench[:, LEFT_FZ] + wrench[:, RIGHT_FZ]))]


def spatial_samples(
    policy: BIPPolicy,
    offset: np.ndarray | None,
    phase: float = 0.55,
    samples: int = 200,
    seed: int = EVAL_SEED + 7,
) -> np.ndarray:
    """`samples` predicted bracket paths (samples, points, xyz) from the belief once the estimated
    phase of a rollout from `seed` (varied start) reaches `phase`, with the wrench readings offset
    by `offset` from then on (the contact a peg top would cause), or as they are when None."""
    env = _make_env(variation=True)
    try:
        obs = env.reset(seed)
        policy.reset()
        for _ in range(SUITES.get(SUITE).max_steps):
            if float(policy.filter.phase.mean()) >= phase:
                break
            obs = env.step(policy.select_action(obs)).observation
        else:
            raise RuntimeError(f"the estimated phase did not reach {phase} within a rollout")
        if offset is not None:
            env.offset_readings(wrench=offset)
        prediction = policy.predict(env.observation(), samples=samples)
    finally:
        env.close()
    start, _ = prediction.extras["columns"]["object"]
    return prediction.samples.numpy()[:, :, start : start + 3]


def filter_timing(policy: BIPPolicy, repeats: int = 200, seed: int = EVAL_SEED) -> dict[str, float]:
    """Milliseconds per filter update with every modality the policy reads observed (`ensemble`: the
    update the policy runs; `dense`: the full-covariance reference), and the sizes involved."""
    observable = [m.name for m in policy.modality_list if m.feature in policy.config.input_features]
    env = _make_env()
    try:
        obs = env.reset(seed)
    finally:
        env.close()
    policy.reset(observed=observable)
    y = policy.observed_values(obs)
    f = policy.filter
    results = {}
    for name, update in (
        ("ensemble", lambda: f.update(y, f.members.copy())),
        ("dense", lambda: f.dense_update(y)),
    ):
        update()  # warm-up
        start = time.perf_counter()
        for _ in range(repeats):
            update()
        results[name] = (time.perf_counter() - start) / repeats * 1000
    results["members"] = float(len(f.members))
    results["state_dims"] = float(f.members.shape[1])
    results["observed_dims"] = float(len(y))
    return results
