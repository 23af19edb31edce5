"""The insertion experts' success rate per teaching modality x start-pose variation, with a report.

Runs each scripted demonstrator on fresh seeds (no cameras: success does not depend on them), in
parallel worker processes, and writes metrics.json, report.md and report.html with the success
table, a plot of one teleop and one kinesthetic episode's wrist wrenches, and the force at which the
bracket slips in the grasp per direction (what the disturbances' `SAFE_FORCE` is chosen from) and
the arms' stiffness at the bracket:

    .venv/bin/python scripts/eval_insertion_expert.py --episodes 40 --out outputs/insertion_expert
    .venv/bin/python scripts/eval_insertion_expert.py --smoke --out /tmp/expert   # one episode a cell
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from mmhub.envs import make_env
from mmhub.envs.insertion.disturbances import SAFE_FORCE, bracket_stiffness, grasp_slip_force
from mmhub.envs.insertion.env import run_demonstration
from mmhub.envs.insertion.suite import MODALITIES

from mmhub.collect import episode_seed
from mmhub.parallel import progress_map
from mmhub.reports import Report, Table, plt, write_report


def run(job: tuple[str, bool, int]) -> dict:
    modality, variation, seed = job
    env = make_env("insertion", variation=variation)
    try:
        observations, _, expert = run_demonstration(env, modality, seed)
        return {
            "modality": modality,
            "variation": variation,
            "seed": seed,
            "success": env.success(),
            "steps": len(observations),
            "attempts": expert.plan.attempts,
            "wrench": np.array([o["observation.wrench"] for o in observations]),
            "height": np.array([o["observation.environment_state"][2] for o in observations]),
        }
    finally:
        env.close()


def wrench_figure(teleop: dict, kinesthetic: dict) -> plt.Figure:
    figure, axes = plt.subplots(2, 2, figsize=(11, 6), sharex="col")
    for column, result in enumerate((teleop, kinesthetic)):
        time = np.arange(len(result["wrench"])) / 20.0
        wrench = result["wrench"]
        for i, name in enumerate(("fx", "fy", "fz")):
            axes[0, column].plot(time, wrench[:, i], label=f"left {name}")
            axes[0, column].plot(time, wrench[:, 6 + i], "--", label=f"right {name}")
        axes[0, column].set_title(
            f"{result['modality']} (seed {result['seed']}, {result['attempts']} lowering attempt(s))"
        )
        axes[0, column].set_ylabel("force (N, sensor frame)")
        axes[1, column].plot(time, (result["height"] - result["height"][-1]) * 100, color="k")
        axes[1, column].set_ylabel("bracket height above seated (cm)")
        axes[1, column].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7, ncol=2)
    for row in axes:
        row[1].sharey(row[0])
    return figure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=40, help="episodes per modality x variation")
    parser.add_argument("--out", default=None, help="default outputs/insertion_expert; --smoke: a temp dir")
    parser.add_argument("--seed", type=int, default=1000, help="base seed (collections start at 0)")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--smoke", action="store_true", help="one episode per modality x variation")
    args = parser.parse_args()
    if args.smoke:
        args.episodes = 1
    out = Path(
        args.out or (tempfile.mkdtemp(prefix="mmhub-expert-") if args.smoke else "outputs/insertion_expert")
    )
    out.mkdir(parents=True, exist_ok=True)
    cells = [(m, v) for m in MODALITIES for v in (False, True)]
    jobs = [
        (m, v, episode_seed(args.seed + 10 * c, i))
        for c, (m, v) in enumerate(cells)
        for i in range(args.episodes)
    ]
    results = progress_map(run, jobs, args.workers, "expert episodes")

    report = Report("Insertion experts: success per teaching modality and start-pose variation")
    rows = []
    for modality, variation in cells:
        cell = [r for r in results if r["modality"] == modality and r["variation"] == variation]
        wins = sum(r["success"] for r in cell)
        key = f"{modality}_{'varied' if variation else 'fixed'}"
        report.metrics[f"success_rate_{key}"] = wins / len(cell)
        report.metrics[f"mean_steps_{key}"] = float(np.mean([r["steps"] for r in cell]))
        rows.append(
            [
                modality,
                "varied +-3 cm" if variation else "fixed",
                f"{wins}/{len(cell)}",
                100.0 * wins / len(cell),
                float(np.mean([r["steps"] for r in cell])),
                float(np.mean([r["attempts"] > 1 for r in cell]) * 100),
            ]
        )
    report.tables.append(
        Table(
            "Expert success",
            [
                "modality",
                "start pose",
                "successes",
                "success %",
                "mean steps (20 Hz)",
                "% with a re-try after a peg-top contact",
            ],
            rows,
        )
    )
    failures = [
        f"{r['modality']}/{'varied' if r['variation'] else 'fixed'} seed {r['seed']}"
        for r in results
        if not r["success"]
    ]
    report.notes.append(
        f"{len(results)} episodes, seeds from base {args.seed}. Failures: {', '.join(failures) or 'none'}."
    )
    # one episode of each modality that touched a peg top, so the contact (or its absence) shows
    pick = {
        m: next(
            (r for r in results if r["modality"] == m and r["attempts"] > 1),
            next(r for r in results if r["modality"] == m),
        )
        for m in MODALITIES
    }
    report.add_figure(
        out,
        "wrenches.png",
        "Wrist forces, teleop vs kinesthetic (one episode each)",
        wrench_figure(pick["teleop"], pick["kinesthetic"]),
    )
    env = make_env("insertion")
    try:
        directions = {
            f"{sign}{axis}": s * np.eye(3)[i]
            for i, axis in enumerate("xyz")
            for sign, s in (("+", 1), ("-", -1))
        }
        slips = {name: grasp_slip_force(env, d) for name, d in directions.items()}
        stiffness = {axis: bracket_stiffness(env, np.eye(3)[i]) for i, axis in enumerate("xyz")}
    finally:
        env.close()
    report.metrics["grasp_slip_force_n"] = slips
    report.metrics["bracket_stiffness_n_per_m"] = stiffness
    report.tables.append(
        Table(
            f"Force at which the bracket slips 3 mm in the grasp, arms still (safe force: {SAFE_FORCE:g} N)",
            ["direction (world)", "slips at (N)"],
            [[name, force] for name, force in slips.items()],
        )
    )
    report.tables.append(
        Table(
            "The arms' stiffness at the bracket (10 N push, arms holding their joints; suite's joint_kp)",
            ["axis (world)", "N/m"],
            [[axis, value] for axis, value in stiffness.items()],
        )
    )
    print(write_report(report, out))
    print("grasp slips at (N):", slips)
    print("stiffness at the bracket (N/m):", {k: round(v) for k, v in stiffness.items()})
    for row in rows:
        print(f"{row[0]:12s} {row[1]:14s} {row[2]:>6s}  {row[3]:.1f}%  mean steps {row[4]:.0f}")


if __name__ == "__main__":
    main()
