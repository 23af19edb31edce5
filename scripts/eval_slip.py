"""The research's slip-control evaluation, end to end, on this machine.

1. data: 100 demonstrations of a 180-degree slip with each training object (1 and 2);
2. `mmhub train dpm` on them (70/20/10 split by episode, balanced angles);
3. offline: prediction error per target angle and Monte Carlo dropout spread (`mmhub eval --dataset`);
4. the controller's lookahead l: rollouts to a 90-degree target with the training objects for
   each l (a config override, the run folder is left as trained), the curve plotted, the best l
   written to lookahead.json;
5. `mmhub eval --env slip --target 90 --trials 10 --set lookahead=<best>`: every object, static and
   dynamic variant.

    python scripts/eval_slip.py --out outputs/slip          # about 25 min on 2 cores
    python scripts/eval_slip.py --episodes 4 --steps 50 --trials 1 --search-trials 1 --out /tmp/s
    python scripts/eval_slip.py --smoke --out /tmp/s        # the same steps on tiny data, a minute or two
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from mmhub.evaluation import TUNING_SEED  # noqa: E402 - after the rendering backend is chosen

LOOKAHEADS = (0, 5, 10, 14, 17, 19, 20)
SEARCH_SEED = TUNING_SEED  # the search's trials never use the final evaluation's seeds
TARGET = 90.0
# --smoke: 1 demo per training object, 3 training steps, 1 trial per cell, two lookaheads, the final
# evaluation on the first training object only, and trials that end within a second (grip opened
# wide: the object drops), so every step runs in a few minutes
SMOKE = {"episodes": 1, "steps": 3, "trials": 1, "search_trials": 1}
SMOKE_LOOKAHEADS = (0, 19)
SMOKE_TRIAL = {"loosening_units": 30}


def _search_trials(job: tuple[str, int, int, int, dict]) -> tuple[int, list[tuple[float, bool]]]:
    from mmhub.evaluation import rollout

    run, lookahead, obj, trials, env_options = job
    results = rollout(
        run,
        "slip",
        trials,
        seed=SEARCH_SEED,
        progress=False,
        overrides={"lookahead": str(lookahead)},
        object=obj,
        target=TARGET,
        **env_options,
    )
    return lookahead, [(r.info["angle"] - TARGET, bool(r.success)) for r in results]


def collect_data(root: Path, episodes: int) -> Path:
    """`episodes` demonstrations of each training object, one batch per object (resumable)."""
    from mmhub.envs.slip.objects import TRAINING_OBJECTS

    from mmhub.collect import collect_batches

    batches = [(episodes * (i + 1), {"object": obj}) for i, obj in enumerate(TRAINING_OBJECTS)]
    return collect_batches("slip", root, batches)


def search_lookahead(
    run: Path,
    trials: int,
    out: Path,
    workers: int,
    lookaheads: tuple[int, ...] = LOOKAHEADS,
    env_options: dict | None = None,
) -> tuple[int, list[dict]]:
    from mmhub.envs.slip.objects import TRAINING_OBJECTS

    from mmhub.parallel import progress_map, single_thread_torch

    jobs = [(str(run), la, obj, trials, env_options or {}) for la in lookaheads for obj in TRAINING_OBJECTS]
    outcomes: dict[int, list[tuple[float, bool]]] = {la: [] for la in lookaheads}
    for lookahead, runs in progress_map(
        _search_trials, jobs, workers, "lookahead", initializer=single_thread_torch
    ):
        outcomes[lookahead] += runs
    curve = []
    for la in lookaheads:
        offsets = [o for o, _ in outcomes[la]]
        curve.append(
            {
                "lookahead": la,
                "trials": len(offsets),
                "mean_offset_deg": sum(offsets) / len(offsets),
                "mean_abs_offset_deg": sum(abs(o) for o in offsets) / len(offsets),
                "success_rate": sum(s for _, s in outcomes[la]) / len(offsets),
            }
        )
    best = min(curve, key=lambda c: c["mean_abs_offset_deg"])["lookahead"]
    _plot_curve(curve, best, out / "lookahead.png")
    return best, curve


def _plot_curve(curve: list[dict], best: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 3.5))
    xs = [c["lookahead"] for c in curve]
    axis.plot(xs, [c["mean_offset_deg"] for c in curve], marker="o", label="mean offset")
    axis.plot(xs, [c["mean_abs_offset_deg"] for c in curve], marker="s", label="mean |offset|")
    axis.axhline(0, color="grey", lw=0.8)
    axis.axvline(best, color="tab:green", ls="--", label=f"chosen l = {best}")
    axis.set_xlabel("lookahead l (steps of 10 ms)")
    axis.set_ylabel("final angle - 90 (deg)")
    axis.set_title("training objects 1 and 2")
    axis.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def main() -> None:
    from mmhub.envs.slip.objects import TRAINING_OBJECTS

    from mmhub.evaluation import evaluate
    from mmhub.training import train

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=None, help="default outputs/slip; --smoke: a temp dir")
    parser.add_argument("--episodes", type=int, default=100, help="demonstrations per training object")
    parser.add_argument("--steps", type=int, default=4000, help="DPM training steps")
    parser.add_argument("--trials", type=int, default=10, help="trials per object in the final evaluation")
    parser.add_argument("--search-trials", type=int, default=5, help="trials per training object and l")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--smoke", action="store_true", help="every step on tiny data (sets the counts)")
    args = parser.parse_args()
    if args.smoke:
        vars(args).update(SMOKE)
    out = args.out or (Path(tempfile.mkdtemp(prefix="mmhub-slip-")) if args.smoke else Path("outputs/slip"))
    out.mkdir(parents=True, exist_ok=True)

    data = collect_data(out / "data" / "train", args.episodes)
    run = out / "dpm"
    if not (run / "config.json").exists():
        train("dpm", data, run, {"steps": str(args.steps)})
    evaluate(run, out / "offline", dataset=data)

    lookaheads, trial = (SMOKE_LOOKAHEADS, SMOKE_TRIAL) if args.smoke else (LOOKAHEADS, {})
    best, curve = search_lookahead(run, args.search_trials, out, args.workers, lookaheads, trial)
    (out / "lookahead.json").write_text(json.dumps({"chosen": best, "curve": curve}, indent=2))

    if args.smoke:  # the suite runs every object unless one is named
        trial = {**trial, "object": TRAINING_OBJECTS[0]}
    for name, options in (("static", {}), ("dynamic", {"dynamic": True})):
        evaluate(
            run,
            out / name,
            env="slip",
            episodes=args.trials,
            env_options={"target": TARGET, **options, **trial},
            overrides={"lookahead": str(best)},  # the run folder keeps its trained config
        )
    _summary(out, best, curve)


def _summary(out: Path, best: int, curve: list[dict]) -> None:
    from mmhub.envs.slip.objects import TRAINING_OBJECTS
    from mmhub.envs.slip.suite import TOLERANCE

    offline = json.loads((out / "offline" / "metrics.json").read_text())["offline"]
    lines = ["# Slip control with the DPM", "", "## Offline (test split)", ""]
    lines += [
        f"- {k}: {v:.3g}" if isinstance(v, float) else f"- {k}: {v}"
        for k, v in offline.items()
        if k != "episodes"
    ]
    lines += [
        "",
        f"## Lookahead search (chosen l = {best})",
        "",
        "| l | trials | mean offset | mean abs offset | success |",
    ]
    lines += ["|---|---|---|---|---|"]
    lines += [
        f"| {c['lookahead']} | {c['trials']} | {c['mean_offset_deg']:+.1f} | "
        f"{c['mean_abs_offset_deg']:.1f} | {100 * c['success_rate']:.0f}% |"
        for c in curve
    ]
    for name in ("static", "dynamic"):
        per_object = json.loads((out / name / "metrics.json").read_text())["per_object"]
        ok = [int(i) for i, m in per_object.items() if abs(m["mean_offset_deg"]) <= TOLERANCE]
        unseen = [i for i in ok if i not in TRAINING_OBJECTS]
        lines += ["", f"## {name}: final angle - 90 per object", "", "| object | mean | std | mean abs |"]
        lines += ["|---|---|---|---|"]
        lines += [
            f"| {i} | {m['mean_offset_deg']:+.1f} | {m['std_deg']:.1f} | {m['mean_abs_offset_deg']:.1f} |"
            for i, m in per_object.items()
        ]
        lines += [
            "",
            f"Mean within +-{TOLERANCE:.0f} deg: {len(ok)} of {len(per_object)} objects "
            f"({len(unseen)} of 6 unseen).",
        ]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    print(f"summary written to {out / 'report.md'}")


if __name__ == "__main__":
    main()
