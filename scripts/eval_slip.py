"""The research's slip-control evaluation, end to end, on this machine.

1. data: 100 demonstrations of a 180-degree slip with each training object (1 and 2);
2. `mmhub train dpm` on them (70/20/10 split by episode, balanced angles);
3. offline: prediction error per target angle and Monte Carlo dropout spread (`mmhub eval --dataset`);
4. the controller's lookahead l: rollouts to a 90-degree target with the training objects for
   each l, the curve plotted, the best l written into the run's config;
5. `mmhub eval --env slip --target 90 --trials 10`: every object, static and dynamic variant.

    python scripts/eval_slip.py --out outputs/slip          # about 25 min on 2 cores
    python scripts/eval_slip.py --episodes 4 --steps 50 --trials 1 --search-trials 1 --out /tmp/s
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

LOOKAHEADS = (0, 5, 10, 14, 17, 19, 20)
SEARCH_SEED = 2_000_000  # the search's trials use other seeds than the final evaluation's
TARGET = 90.0


def _search_trials(job: tuple[str, int, int, int]) -> tuple[int, int, list[tuple[float, bool]]]:
    import torch

    from mmhub.evaluation import rollout
    from mmhub.policy import load_policy

    run, lookahead, obj, trials = job
    torch.set_num_threads(1)
    policy = load_policy(run)
    policy.config.lookahead = lookahead
    results = rollout(policy, "slip", trials, seed=SEARCH_SEED, progress=False, object=obj, target=TARGET)
    return lookahead, obj, [(r.info["angle"] - TARGET, bool(r.success)) for r in results]


def collect_data(root: Path, episodes: int) -> Path:
    from mmhub.collect import collect
    from mmhub.datasets.recorder import read_episode_info

    if not (root / "meta" / "info.json").exists():
        collect("slip", episodes, root, options={"object": "1"})
    held = len(read_episode_info(root))
    if held < 2 * episodes:
        resume = held > episodes  # the appended batch was interrupted: continue it
        collect("slip", 2 * episodes, root, options={"object": "2"}, append=not resume, resume=resume)
    return root


def search_lookahead(run: Path, trials: int, out: Path, workers: int) -> tuple[int, list[dict]]:
    from mmhub.envs.slip.objects import TRAINING_OBJECTS
    from tqdm import tqdm

    jobs = [(str(run), la, obj, trials) for la in LOOKAHEADS for obj in TRAINING_OBJECTS]
    outcomes: dict[int, list[tuple[float, bool]]] = {la: [] for la in LOOKAHEADS}
    with mp.get_context("spawn").Pool(workers) as pool:
        for lookahead, _, runs in tqdm(
            pool.imap_unordered(_search_trials, jobs), total=len(jobs), desc="lookahead"
        ):
            outcomes[lookahead] += runs
    curve = []
    for la in LOOKAHEADS:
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
    from mmhub.evaluation import evaluate
    from mmhub.policy import load_policy
    from mmhub.training import train

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("outputs/slip"))
    parser.add_argument("--episodes", type=int, default=100, help="demonstrations per training object")
    parser.add_argument("--steps", type=int, default=4000, help="DPM training steps")
    parser.add_argument("--trials", type=int, default=10, help="trials per object in the final evaluation")
    parser.add_argument("--search-trials", type=int, default=5, help="trials per training object and l")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    data = collect_data(args.out / "data" / "train", args.episodes)
    run = args.out / "dpm"
    if not (run / "config.json").exists():
        train("dpm", data, run, {"steps": str(args.steps)})
    evaluate(run, args.out / "offline", dataset=data)

    best, curve = search_lookahead(run, args.search_trials, args.out, args.workers)
    policy = load_policy(run)
    policy.config.lookahead = best
    policy.save_pretrained(run)  # the run's controller uses the chosen lookahead from now on
    (args.out / "lookahead.json").write_text(json.dumps({"chosen": best, "curve": curve}, indent=2))

    for name, options in (("static", {}), ("dynamic", {"dynamic": True})):
        evaluate(
            run, args.out / name, env="slip", episodes=args.trials, env_options={"target": TARGET, **options}
        )
    _summary(args.out, best, curve)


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
