"""How long one closed-loop step of the language visuomotor policy takes on this CPU: `predict` with
250 Monte Carlo dropout copies batched, against the deterministic step (samples=1) in this process.

    python scripts/bench_lang_visuomotor.py --run outputs/runs/lang_visuomotor   # a trained run
    python scripts/bench_lang_visuomotor.py          # freshly initialised with the tabletop shapes
    python scripts/bench_lang_visuomotor.py --smoke  # samples 1 and 250, a handful of steps

Each round, per sample count: reset, the first step (it starts the sub-task: detections and task
embedding, once), warm-up steps, then timed steady-state steps along a smooth joint path; rounds
alternate the sample counts so a busy machine slows all of them alike. Prints median and p90 ms
per step, the ratio to samples=1, the trajectory future's share of the step (part of `predict`),
the sub-task start, and whether the 20 ms goal holds at 250 copies; writes metrics.json to --out.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

GOAL_MS = 20.0  # one control step with its Monte Carlo spread
MC_SAMPLES = 250  # Monte Carlo dropout copies of the goal
SAMPLES = (1, 50, MC_SAMPLES, 1000)
INSTRUCTION = "pour a little into the small round bowl"
# a pour scene in the overview image: (class id, ymin, xmin, ymax, xmax) per slot; ids 1-10 round
# bowls, 11-20 square bowls, 21-23 cups; class 3 is the only small round bowl
SCENE = (
    (3, 0.52, 0.10, 0.66, 0.22),
    (14, 0.48, 0.34, 0.68, 0.50),
    (8, 0.60, 0.62, 0.80, 0.78),
    (17, 0.20, 0.70, 0.32, 0.80),
    (21, 0.30, 0.40, 0.42, 0.46),
    (23, 0.12, 0.18, 0.24, 0.24),
)
# the acting UR5e's joints (rad) from above the cup towards the bowl, and its gripper opening (m)
PATH_START = (0.0, -1.57, 1.57, -1.57, -1.57, 0.0, 0.085)
PATH_END = (0.45, -1.25, 1.35, -1.75, -1.57, 1.9, 0.050)
SMOKE = {"samples": (1, MC_SAMPLES), "rounds": 1, "steps": 5, "warmup": 2, "starts": 3}


def observations(steps: int) -> list[dict]:
    """A sub-task's observations: the state along PATH_START..PATH_END, the scene, the instruction."""
    objects = np.asarray(SCENE, np.float32).reshape(-1)
    path = np.linspace(PATH_START, PATH_END, steps, dtype=np.float32)
    return [{"observation.state": s, "annotation.objects": objects, "task": INSTRUCTION} for s in path]


class FutureTimer:
    """Stands in for the policy's `_future` (the trajectory extras inside `predict`): times each call
    in place and keeps its last inputs and outputs."""

    def __init__(self, policy) -> None:
        self.future = policy._future
        self.ms: list[float] = []
        self.inputs, self.outputs = None, None
        policy._future = self  # an instance attribute: predict's self._future now calls this

    def __call__(self, *inputs):
        start = time.perf_counter()
        self.outputs = self.future(*inputs)
        self.ms.append((time.perf_counter() - start) * 1000)
        self.inputs = inputs
        return self.outputs


def _ms(fn) -> float:
    start = time.perf_counter()
    fn()
    return (time.perf_counter() - start) * 1000


def _reductions(phases: torch.Tensor, future: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """What predict computes from the future for its extras: mean and spread over the copies."""
    spread = future.std(0) if len(future) > 1 else torch.zeros_like(future[0])
    return future.mean(0), spread, phases.mean(0)


def build_policy(run: str | None):
    """The trained policy in `run`, or one freshly initialised with the tabletop schema's shapes."""
    from mmhub.policy import load_policy
    from mmhub.registry import POLICIES, SUITES

    if run:
        # candidates from annotation.objects: a detector reads one image per sub-task, not per step
        policy = load_policy(run, {"detections": "ground_truth"})
        if policy.name != "lang_visuomotor":
            raise SystemExit(f"{run} holds a {policy.name} policy, not lang_visuomotor")
        return policy
    family = POLICIES.get("lang_visuomotor")
    schema = SUITES.get("tabletop").schema
    shapes = {key: list(schema[key].shape) for key in family.config_class().windows()}
    torch.manual_seed(0)
    return family(family.config_class(feature_shapes=shapes)).eval()


def steady_steps(policy, timer: FutureTimer, path: list[dict], samples: int, warmup: int) -> dict:
    """One sub-task: its first step, `warmup` untimed steps, then one timed step per remaining
    observation (ms per step, ms of the future inside it, the future's length in steps), and the
    extras' mean and spread over the last future's copies, timed alone."""
    policy.reset()
    first = _ms(lambda: policy.predict(path[0], samples=samples))
    for observation in path[1 : 1 + warmup]:
        policy.predict(observation, samples=samples)
    step, lengths, timer.ms = [], [], []
    for observation in path[1 + warmup :]:
        start = time.perf_counter()
        prediction = policy.predict(observation, samples=samples)
        step.append((time.perf_counter() - start) * 1000)
        lengths.append(len(prediction.extras["trajectory_phase"]))
    phases, future = timer.outputs
    reductions = [_ms(lambda: _reductions(phases, future)) for _ in range(5)]
    return {
        "first": [first],
        "step": step,
        "future": list(timer.ms),
        "lengths": lengths,
        "reductions": reductions,
    }


def future_cost(timer: FutureTimer, samples: int, steps: int, repeats: int) -> float:
    """ms of the future plus its reductions over `steps` coming steps for `samples` copies, from the
    last step's primitive weights: the phase at 0 and every copy's Delta at 1 (a sub-task's start)."""
    weights = timer.inputs[0]
    phase = torch.zeros(samples)
    step = torch.full((samples,), 1.0 / steps)  # `steps` entries: _future clamps at max_length
    with torch.no_grad():
        ms = [_ms(lambda: _reductions(*timer.future(weights, phase, step))) for _ in range(repeats + 1)]
    return float(np.median(ms[1:]))


def main() -> None:
    from tqdm import tqdm

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--run", default=None, help="trained lang_visuomotor run (default: freshly initialised)"
    )
    parser.add_argument(
        "--samples", type=int, nargs="+", default=list(SAMPLES), help="1 and 250 are always in"
    )
    parser.add_argument("--rounds", type=int, default=5, help="sub-tasks per sample count, alternating")
    parser.add_argument("--steps", type=int, default=40, help="timed steady-state steps per round")
    parser.add_argument("--warmup", type=int, default=10, help="untimed steps after the first of each round")
    parser.add_argument("--starts", type=int, default=20, help="sub-task starts timed (samples=1)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (an evaluation worker uses 1)")
    parser.add_argument(
        "--out", default=None, help="default outputs/bench/lang_visuomotor; --smoke: a temp dir"
    )
    parser.add_argument("--smoke", action="store_true", help="samples 1 and 250, one round of 5 steps")
    args = parser.parse_args()
    if args.smoke:
        for key, value in SMOKE.items():
            setattr(args, key, value)
    out = Path(
        args.out
        or (tempfile.mkdtemp(prefix="mmhub-bench-lv-") if args.smoke else "outputs/bench/lang_visuomotor")
    )
    torch.set_num_threads(args.threads)
    load_before = os.getloadavg()

    policy = build_policy(args.run)
    model = f"trained {args.run}" if args.run else "untrained (fresh init; timing needs no trained weights)"
    max_length = policy.config.max_length
    timer = FutureTimer(policy)
    samples = sorted({1, MC_SAMPLES, *args.samples})
    path = observations(1 + args.warmup + args.steps)

    # the sub-task start, as the first step after reset minus the step that follows it, in pairs
    pairs = []
    for _ in tqdm(range(args.starts), desc="sub-task starts", leave=False):
        policy.reset()
        pairs.append((_ms(lambda: policy.predict(path[0])), _ms(lambda: policy.predict(path[1]))))
    first_ms, next_ms = (float(np.median(column)) for column in zip(*pairs, strict=True))

    runs = {n: {"first": [], "step": [], "future": [], "lengths": [], "reductions": []} for n in samples}
    with tqdm(total=args.rounds * len(samples), desc="rounds x samples", leave=False) as bar:
        for _ in range(args.rounds):
            for n in samples:
                for key, values in steady_steps(policy, timer, path, n, args.warmup).items():
                    runs[n][key] += values
                bar.update()
    worst = {n: future_cost(timer, n, max_length, 2 if args.smoke else 10) for n in samples}
    load_after = os.getloadavg()

    rows = {}
    for n in samples:
        step = np.asarray(runs[n]["step"])
        future = float(np.median(runs[n]["future"]) + np.median(runs[n]["reductions"]))
        rows[n] = {
            "median_ms": float(np.median(step)),
            "p90_ms": float(np.percentile(step, 90)),
            "first_step_ms": float(np.median(runs[n]["first"])),
            "future_ms": future,  # _future timed in place + its mean/std over copies timed alone
            "future_steps": int(np.median(runs[n]["lengths"])),
            f"future_ms_at_{max_length}_steps": worst[n],
            "steps_timed": len(step),
        }
    base = rows[1]["median_ms"]
    for row in rows.values():
        row["ratio"] = row["median_ms"] / base
    goal = rows[MC_SAMPLES]
    met = goal["median_ms"] < GOAL_MS
    # the future grows with the steps left: a trained model starts a sub-task at phase 0
    at_max_length = goal["median_ms"] - goal["future_ms"] + goal[f"future_ms_at_{max_length}_steps"]

    print(f"model: {model}")
    print(
        f"torch threads: {torch.get_num_threads()}; cpu: {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores; load average {load_before[0]:.2f} before, {load_after[0]:.2f} after"
    )
    print(f"instruction: {INSTRUCTION!r}; {args.rounds} rounds x {args.steps} timed steps per sample count")
    print(
        f"{'samples':>7} {'median ms':>10} {'p90 ms':>8} {'ratio':>7} {'first ms':>9} "
        f"{'future ms':>10} {'share':>6} {'K':>4} {f'future@{max_length}':>11}"
    )
    for n, row in rows.items():
        share = row["future_ms"] / row["median_ms"]
        print(
            f"{n:>7} {row['median_ms']:10.2f} {row['p90_ms']:8.2f} {row['ratio']:6.2f}x "
            f"{row['first_step_ms']:9.2f} {row['future_ms']:10.2f} {share:6.0%} "
            f"{row['future_steps']:>4} {row[f'future_ms_at_{max_length}_steps']:11.2f}"
        )
    print(
        "ratio: median against samples=1 (baseline, 1.00x); first: the step that starts the sub-task; "
        f"future: the trajectory extras (K coming steps) in the step; future@{max_length}: the same at "
        f"K={max_length} (phase 0, Delta 1)"
    )
    print(
        f"sub-task start (detections + task embedding, once per sub-task): {first_ms - next_ms:.2f} ms "
        f"(first step {first_ms:.2f} ms - next step {next_ms:.2f} ms, median of {args.starts})"
    )
    print(
        f"goal: {MC_SAMPLES} copies under {GOAL_MS:.0f} ms per step: {'met' if met else 'NOT met'} "
        f"(median {goal['median_ms']:.2f} ms, p90 {goal['p90_ms']:.2f} ms, {goal['ratio']:.2f}x samples=1)"
    )

    print(
        f"at K={max_length} coming steps (a sub-task's start, phase 0) a {MC_SAMPLES}-copy step would take "
        f"about {at_max_length:.1f} ms (median - future + future@{max_length}): the goal "
        f"{'holds' if at_max_length < GOAL_MS else 'does not hold'} there"
    )

    metrics = {
        "model": model,
        "trained": bool(args.run),
        "instruction": INSTRUCTION,
        "torch_threads": torch.get_num_threads(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_average": {"before": load_before[0], "after": load_after[0]},
        "rounds": args.rounds,
        "warmup_steps": args.warmup,
        "max_length": max_length,
        "samples": {str(n): row for n, row in rows.items()},
        "subtask_start_ms": first_ms - next_ms,
        "goal_ms": GOAL_MS,
        "goal_samples": MC_SAMPLES,
        "goal_met": met,
        f"step_ms_at_{max_length}_steps_estimate": at_max_length,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1) + "\n")
    print(f"metrics written to {out / 'metrics.json'}")


if __name__ == "__main__":
    main()
