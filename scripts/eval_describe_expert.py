"""Expert success on the describe suite: every task with either arm, through the suite's own success
predicates (no cameras: the predicates read the simulator), in parallel workers; writes
metrics.json and report.md/html with the table per task and arm, and each failure's measures:

    .venv/bin/python scripts/eval_describe_expert.py --scenes 20 --out outputs/describe_expert

`--option KEY=VALUE` runs the scenes under a suite option (`lighting=random`, `rotate=45`,
`objects=novel`, `pairs=held_out`). With `--datasets D [D ...]` it simulates nothing and reads the
same numbers from what `mmhub collect describe` recorded per episode (`expert_success`, `outcome`).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from mmhub.envs.common.features import ARMS
from mmhub.envs.describe.suite import DescribeOptions, env_settings

from mmhub.collect import episode_seed
from mmhub.datasets.format import read_episode_info
from mmhub.parallel import progress_map
from mmhub.reports import Report, Table, write_report

SEED = 4_000_000  # scenes far from collection (0...) and rollout (1,000,000...) seeds
GOAL = 95.0  # % per expert (the issue's)


_ENVS: dict = {}


def expert_trial(job: tuple[int, dict]) -> dict:
    from mmhub.envs.describe.env import DescribeEnv

    seed, options = job
    settings = env_settings(DescribeOptions.parse(options))
    objects = settings.pop("objects")
    if objects not in _ENVS:  # one env per worker and geometry: building one costs seconds
        _ENVS[objects] = DescribeEnv(objects=objects)
    env = _ENVS[objects]
    env.configure(**settings)
    start = time.perf_counter()
    env.reset(seed)
    steps = 0
    for joints, grips in env.expert_plan():
        env.step(np.concatenate([joints, grips]))
        steps += 1
    result = env.outcome()
    return {
        "seed": seed,
        "task": env.plan.task,
        "agent": env.plan.agent,
        "object": env.plan.acted,
        "expert_success": result.success,
        "outcome": result.measures,
        "steps": steps,
        "seconds": time.perf_counter() - start,
    }


def recorded_results(roots: list[str]) -> list[dict]:
    """The per-episode records of collected datasets."""
    return [record for root in roots for record in read_episode_info(Path(root))]


def success_rows(results: list[dict]) -> tuple[list[list], dict]:
    """Per task: successes with each arm and together, against the goal."""
    rows, rates = [], {}
    for task in dict.fromkeys(r["task"] for r in results):
        runs = [r for r in results if r["task"] == task]
        cells = []
        for arm in ARMS:
            mine = [r["expert_success"] for r in runs if r["agent"] == arm]
            cells.append(f"{sum(mine)}/{len(mine)}")
        rate = 100.0 * float(np.mean([r["expert_success"] for r in runs]))
        rates[task] = rate / 100
        rows.append([task, *cells, rate, "yes" if rate >= GOAL else "no"])
    return rows, rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20, help="scenes per task and arm")
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", default="outputs/describe_expert")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--datasets", nargs="+", help="describe datasets: read their episodes' records")
    parser.add_argument("--smoke", action="store_true", help="1 pick per arm: the code path in seconds")
    args = parser.parse_args()
    if args.smoke:
        args.scenes, args.option = 1, [*args.option, "task=pick"]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    options = dict(o.split("=", 1) for o in args.option)
    report = Report("Describe expert: success of the scripted tasks (suite predicates)")
    if args.datasets:
        results = recorded_results(args.datasets)
        source = f"the episodes recorded in {', '.join(Path(d).name for d in args.datasets)}"
    else:
        tasks = DescribeOptions.parse(options).tasks()
        jobs = [
            (episode_seed(SEED, k), {**options, "task": task, "agent": arm})
            for k in range(args.scenes)
            for task in tasks
            for arm in ARMS
        ]
        results = progress_map(expert_trial, jobs, args.workers, "expert describe")
        condition = ", ".join(f"{k}={v}" for k, v in options.items()) or "default options"
        source = f"{args.scenes} scenes per task and arm (seeds from {SEED}), {condition}"
        report.metrics["mean_seconds_per_task_no_camera"] = float(np.mean([r["seconds"] for r in results]))
    rows, rates = success_rows(results)
    report.metrics["success_rate"] = rates
    report.tables.append(
        Table(
            f"Expert success on {source}",
            ["task", "left arm", "right arm", "success %", f">= {GOAL:g}%"],
            rows,
        )
    )
    failures = [
        [r["task"], r["agent"], r.get("object"), r["seed"], str(r["outcome"])]
        for r in results
        if not r["expert_success"]
    ]
    if failures:
        report.tables.append(Table("Failures", ["task", "agent", "object", "seed", "measured"], failures))
    report.metrics["results"] = results
    print(write_report(report, out))


if __name__ == "__main__":
    main()
