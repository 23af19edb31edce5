"""Expert success on the tabletop suite: pick and pour of N scenes, through the suite's own success
predicates (no cameras: the predicates read the simulator), in parallel workers; writes
metrics.json and report.md/html with the table and the delivered fraction per amount:

    .venv/bin/python scripts/eval_tabletop_expert.py --scenes 100 --out outputs/tabletop_expert

With `--datasets D [D ...]` it simulates nothing and reads the same numbers from what `mmhub
collect tabletop` recorded per episode (`expert_success`, `delivered_fraction`, ...).

With `--little-turns A [A ...]` it probes the "a little" pour instead: the expert pours at each fixed
wrist turn without watching the balls, on the first `--scenes` tuning scenes whose pour asks for a
little, and the table counts what each turn delivered (none, a little, everything); `--balls` and
`--ball-radius` change the cup's fill:

    .venv/bin/python scripts/eval_tabletop_expert.py --little-turns 92 96 100 105 110 --scenes 20 \
        --out outputs/tabletop_expert/turns
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from mmhub.envs.tabletop.scene import BALL_RADIUS, NUM_BALLS
from mmhub.envs.tabletop.scoring import COLUMNS, table_row, task_scores

from mmhub.collect import episode_seed
from mmhub.datasets.loading import FrameTable
from mmhub.evaluation import TUNING_SEED
from mmhub.parallel import progress_map
from mmhub.reports import Report, Table, plt, write_report

SEED = 3_000_000  # scenes far from collection (0...) and rollout (1,000,000...) seeds


def expert_trial(job: dict) -> dict:
    """One sub-task by the expert: job = seed, subtask, turn_deg (None: the expert's own) and the
    TabletopEnv settings."""
    from mmhub.envs.tabletop.env import TabletopEnv, run_expert

    seed, subtask, turn = job["seed"], job["subtask"], job.get("turn_deg")
    env = TabletopEnv(subtask=subtask, **job.get("env", {}))
    try:
        start = time.perf_counter()
        _, actions = run_expert(env, seed, turn)
        return {
            "seed": seed,
            "subtask": subtask,
            "turn_deg": turn,
            "success": env.success(),
            "steps": len(actions),
            "seconds": time.perf_counter() - start,
            **{k: v for k, v in env.info().items() if isinstance(v, int | float | str | type(None))},
        }
    finally:
        env.close()


def recorded_results(roots: list[str]) -> list[dict]:
    """The per-episode records of collected datasets, in the shape `expert_trial` returns."""
    from mmhub.envs.tabletop.success import amount_class

    from mmhub.datasets.format import read_episode_info

    results = []
    for root in roots:
        table = FrameTable(root, keys=[])
        for index, record in enumerate(read_episode_info(Path(root))):
            delivered = record.get("delivered_fraction")
            amount = None if delivered is None else amount_class(delivered)
            steps = len(table.episode_frames(index))
            results.append(
                {**record, "success": record["expert_success"], "steps": steps, "amount_delivered": amount}
            )
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=100)
    parser.add_argument("--out", default="outputs/tabletop_expert")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--datasets", nargs="+", help="tabletop datasets: read their episodes' records")
    parser.add_argument(
        "--little-turns", type=float, nargs="+", help="probe 'a little' at these fixed wrist turns (deg)"
    )
    parser.add_argument("--balls", type=int, default=NUM_BALLS, help="balls per cup")
    parser.add_argument("--ball-radius", type=float, default=BALL_RADIUS, help="ball radius (m)")
    parser.add_argument("--smoke", action="store_true", help="2 scenes: the code path in seconds")
    args = parser.parse_args()
    scenes = 2 if args.smoke else args.scenes
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    settings = {"balls_per_cup": args.balls, "ball_radius": args.ball_radius}
    if args.little_turns:
        print(write_report(little_turns_report(args.little_turns, scenes, settings, args.workers, out), out))
        return
    report = Report("Tabletop expert: success of the scripted pick and pour (suite predicates)")
    if args.datasets:
        results = recorded_results(args.datasets)
        source = f"the episodes recorded in {', '.join(Path(d).name for d in args.datasets)}"
    else:
        jobs = [
            {"seed": episode_seed(SEED, k), "subtask": subtask, "env": settings}
            for k in range(scenes)
            for subtask in ("pick", "pour")
        ]
        results = progress_map(expert_trial, jobs, args.workers, "expert tabletop")
        source = f"{scenes} scenes (seeds from {SEED})"
        scores = task_scores((r["subtask"], r["success"], r) for r in results)
        report.metrics["tabletop"] = scores
        report.tables.append(
            Table("The research's Table 4.3 columns, for the expert", list(COLUMNS), [table_row(scores)])
        )
    rows = []
    for subtask, goal in (("pick", 98.0), ("pour", 95.0)):
        runs = [r for r in results if r["subtask"] == subtask]
        rate = 100.0 * np.mean([r["success"] for r in runs])
        rows.append(
            [
                subtask,
                len(runs),
                f"{sum(r['success'] for r in runs)}/{len(runs)}",
                rate,
                goal,
                float(np.mean([r["steps"] for r in runs])),
            ]
        )
        report.metrics[f"{subtask}_success_rate"] = rate / 100
    report.tables.append(
        Table(
            f"Expert success on {source}",
            ["sub-task", "episodes", "successes", "success %", "goal %", "mean steps"],
            rows,
        )
    )
    pours = [r for r in results if r["subtask"] == "pour"]
    amount_rows = []
    figure, axis = plt.subplots(figsize=(6, 3.5))
    for amount in ("little", "everything"):
        delivered = np.array([r["delivered_fraction"] for r in pours if r["amount"] == amount])
        in_target = np.array([r["fraction_in_target"] for r in pours if r["amount"] == amount])
        right = (
            np.mean([r["amount_delivered"] == amount for r in pours if r["amount"] == amount])
            if len(delivered)
            else 0
        )
        amount_rows.append(
            [
                amount,
                len(delivered),
                float(delivered.mean()) if len(delivered) else 0.0,
                float(in_target.mean()) if len(in_target) else 0.0,
                100.0 * right,
            ]
        )
        axis.hist(delivered, bins=np.linspace(0, 1, 8), alpha=0.6, label=amount)
    axis.set_xlabel("delivered fraction of the balls")
    axis.set_ylabel("pours")
    axis.legend()
    report.add_figure(out, "delivered.png", "Delivered fraction per amount asked for", figure)
    report.tables.append(
        Table(
            "Pour quantity",
            ["amount", "pours", "mean delivered", "mean in target", "quantity right %"],
            amount_rows,
        )
    )
    report.metrics["results"] = results
    if not args.datasets:
        seconds = np.mean([r["seconds"] for r in results])
        report.metrics["mean_seconds_per_subtask_no_camera"] = float(seconds)
    print(write_report(report, out))


def little_scenes(count: int) -> list[int]:
    """The first `count` tuning seeds whose pour asks for "a little" (the scene plan is drawn at
    reset, before any motion, so a pick env reads it cheaply)."""
    from mmhub.envs.tabletop.env import TabletopEnv

    env, seeds, seed = TabletopEnv(subtask="pick", balls_per_cup=0), [], TUNING_SEED
    try:
        while len(seeds) < count:
            env.reset(seed)
            if env.plan.amount == "little":
                seeds.append(seed)
            seed += 1
    finally:
        env.close()
    return seeds


def little_turns_report(turns: list[float], scenes: int, settings: dict, workers, out: Path) -> Report:
    """What each fixed turn of an "a little" pour delivers, counted by the suite's amount classes."""
    seeds = little_scenes(scenes)
    jobs = [{"seed": s, "subtask": "pour", "turn_deg": t, "env": settings} for t in turns for s in seeds]
    results = progress_map(expert_trial, jobs, workers, "expert pours at fixed turns")
    classes = ("none", "little", "everything")
    per_turn = {t: [r for r in results if r["turn_deg"] == t] for t in turns}
    counts = {t: [sum(r["amount_delivered"] == c for r in rs) for c in classes] for t, rs in per_turn.items()}
    rows = [
        [
            f"{t:g}",
            *counts[t],
            sum(r["success"] for r in rs),
            float(np.mean([r["delivered_fraction"] for r in rs])),
        ]
        for t, rs in per_turn.items()
    ]
    report = Report("Tabletop expert: what a fixed wrist turn of an 'a little' pour delivers")
    fill = f"{settings['balls_per_cup']} balls of radius {1000 * settings['ball_radius']:.1f} mm per cup"
    report.notes.append(
        f"{len(seeds)} tuning scenes whose pour asks for a little (seeds {seeds[0]:,}..{seeds[-1]:,}), "
        f"{fill}; the expert turns to each angle and back without watching the balls. 'a little' = "
        "some balls left the cup, fewer than the suite's 'everything' share."
    )
    report.tables.append(
        Table(
            "Pours per amount delivered, by wrist turn",
            ["turn (deg)", *classes, "pour success", "mean delivered"],
            rows,
        )
    )
    figure, axis = plt.subplots(figsize=(6, 3.5))
    bottom = np.zeros(len(turns))
    for k, c in enumerate(classes):
        heights = np.array([counts[t][k] for t in turns])
        axis.bar([f"{t:g}" for t in turns], heights, bottom=bottom, label=c)
        bottom += heights
    axis.set_xlabel("wrist turn (deg)")
    axis.set_ylabel("pours")
    axis.legend(title="delivered", loc="upper left", bbox_to_anchor=(1.01, 1))
    report.add_figure(out, "little_turns.png", f"What each turn delivered ({fill})", figure)
    by_turn = {f"{t:g}": dict(zip(classes, counts[t], strict=True)) for t in turns}
    report.metrics.update(scenes=seeds, turns=by_turn)
    report.metrics["results"] = results
    return report


if __name__ == "__main__":
    main()
