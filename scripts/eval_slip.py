"""The research's slip-control evaluation, end to end, on this machine.

1. data: N demonstrations of a 180-degree slip with each of the research's training objects (1
   and 2), static and dynamic variant, then with our two extra training objects (9 and 10) (the
   README's commands at N = 100);
2. `mmhub train dpm` (its run-on law fitted by training, in each run's training conditions) on all of
   them (`dpm`, the README's run), on objects 1 and 2 alone (`dpm_two`: the research's objects,
   the result the extra objects are judged against) and on their static slips alone
   (`dpm_static`: the research's training data);
3. offline: prediction error per target angle and Monte Carlo dropout spread (`mmhub eval --dataset`);
4. the lookahead curve: rollouts to 90 degrees in `dpm`'s training conditions for each lookahead l
   (a config override; the run folder is left as trained), on tuning seeds;
5. `mmhub eval RUN --env slip --target 90 --trials 10`: the research's eight objects, static and
   dynamic variant, every run as trained (what the README's commands give), on reporting seeds.

    python scripts/eval_slip.py --resume --out outputs/slip   # about 55 min on 2 cores from nothing
    python scripts/eval_slip.py --smoke --out /tmp/s          # the same steps on tiny data, minutes
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from mmhub.envs.slip.objects import EXTRA_TRAINING_OBJECTS, TRAINING_OBJECTS  # noqa: E402

from mmhub.evaluation import EVAL_SEED, TUNING_SEED, seed_range  # noqa: E402 - after the GL backend

LOOKAHEADS = (0, 2, 5, 10, 19)
TARGET = 90.0
MEAN_GOAL_DEG = 5.0  # the goal for an object's mean offset
VARIANTS = {"static": {}, "dynamic": {"dynamic": True}}
ALL_TRAINING = (*TRAINING_OBJECTS, *EXTRA_TRAINING_OBJECTS)
RESEARCH_OBJECTS = {"object": ",".join(map(str, TRAINING_OBJECTS))}
# name -> `--where` of its training data
RUNS = {"dpm": None, "dpm_two": RESEARCH_OBJECTS, "dpm_static": {**RESEARCH_OBJECTS, "dynamic": "false"}}
TRAINED_ON = {
    "dpm": f"objects {', '.join(map(str, ALL_TRAINING))}, static and dynamic slips (the README's run)",
    "dpm_two": f"the research's objects {' and '.join(map(str, TRAINING_OBJECTS))}, static and dynamic slips",
    "dpm_static": f"the research's objects {' and '.join(map(str, TRAINING_OBJECTS))}, static slips only "
    "(the research's data)",
}
# --smoke: 1 demo per object and variant, 3 training steps, 1 trial per search cell, two
# lookaheads, the final evaluation on the first training object only, and trials that end within
# a second (grip opened wide: the object drops), so every step runs in minutes
SMOKE = {"episodes": 1, "steps": 3, "trials": 1, "search_trials": 1}
SMOKE_LOOKAHEADS = (0, 19)
SMOKE_TRIAL = {"loosening_units": 30}


def collect_data(root: Path, episodes: int) -> Path:
    """`episodes` demonstrations of each training object, static then dynamic, one batch each
    (resumable): the research's objects first, then ours."""
    from mmhub.collect import collect_batches

    conditions = [
        {"object": o, "dynamic": d}
        for objects in (TRAINING_OBJECTS, EXTRA_TRAINING_OBJECTS)
        for d in (False, True)
        for o in objects
    ]
    return collect_batches("slip", root, [(episodes * (i + 1), c) for i, c in enumerate(conditions)])


def train_runs(data: Path, out: Path, steps: int, training: dict[str, str]) -> dict[str, Path]:
    """Each run trained and its run-on law fitted, or resumed where it stopped."""
    from mmhub.training import train_until_finished

    settings = {"steps": str(steps), **training}
    return {n: train_until_finished("dpm", data, out / n, settings, where=w) for n, w in RUNS.items()}


def kept(resume: bool, path: Path, *runs: Path) -> bool:
    """Whether `--resume` keeps a finished step's output: it exists and is newer than the config of
    every run it came from (a run searched again since, e.g. with new candidates, writes its config)."""
    from mmhub.policy import CONFIG_NAME

    return (
        resume
        and path.exists()
        and all(path.stat().st_mtime > (r / CONFIG_NAME).stat().st_mtime for r in runs)
    )


def latest_tuning(run: Path) -> tuple[list[dict], list[dict]]:
    """The run-on fits and the candidates of the run's latest tuning: the controller records logged
    just before its last "tuned" mark (a resumed run that trained on to a better step tuned again)."""
    from mmhub.runs import read_metrics
    from mmhub.training import TUNED

    records = read_metrics(run)
    marks = [i for i, r in enumerate(records) if r.get("split") == TUNED]
    latest = []
    for record in reversed(records[: marks[-1]] if marks else []):
        if record.get("split") != "controller":
            break
        latest.append(record)
    latest.reverse()
    return [r for r in latest if r.get("fit")], [r for r in latest if not r.get("fit")]


def lookahead_curve(run: Path, trials: int, lookaheads: tuple[int, ...], trial: dict) -> tuple[int, list]:
    from mmhub.policies.dpm.controller_search import search

    conditions = [{"object": o, **v, **trial} for o in ALL_TRAINING for v in VARIANTS.values()]
    best, curve = search(run, [{"lookahead": str(la)} for la in lookaheads], conditions, trials, TARGET)
    return int(curve[best]["lookahead"]), curve


def _plot_curve(curve: list[dict], key: str, chosen: float, label: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 3.5))
    xs = [float(c[key]) for c in curve]
    axis.plot(xs, [c["mean_offset_deg"] for c in curve], marker="o", label="mean offset")
    axis.plot(xs, [c["mean_abs_offset_deg"] for c in curve], marker="s", label="mean |offset|")
    axis.axhline(0, color="grey", lw=0.8)
    axis.axvline(chosen, color="tab:green", ls="--", label=f"chosen {key} = {chosen:g}")
    axis.set_xlabel(label)
    axis.set_ylabel("final angle - 90 (deg)")
    axis.set_title(f"dpm's training objects {ALL_TRAINING}, static and dynamic (tuning seeds)", fontsize=9)
    axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _plot_run_on(run: Path, fits: list[dict], path: Path) -> None:
    """Each close of the training's fit (the velocity source the run chose): the run-on measured
    against the fitted law's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mmhub.policy import load_policy

    policy = load_policy(run)
    fit = next((f for f in fits if f["velocity_source"] == policy.config.velocity_source), None)
    if fit is None or not fit["points"]:
        return
    policy.config = dataclasses.replace(
        policy.config, run_on=fit["run_on"], run_on_force_exponent=fit["run_on_force_exponent"]
    )
    points = fit["points"]
    figure, axis = plt.subplots(figsize=(5.5, 4.5))
    for colour, obj in enumerate(sorted({p["object"] for p in points})):
        for dynamic, marker in ((False, "o"), (True, "^")):
            mine = [p for p in points if p["object"] == obj and p["dynamic"] == dynamic]
            if mine:
                axis.scatter(
                    [policy.run_on(p["velocity"], p["pad_force"]) for p in mine],
                    [p["run_on"] for p in mine],
                    marker=marker,
                    color=f"C{colour}",
                    label=f"object {obj}{', dynamic' if dynamic else ''}",
                )
    top = max(max(p["run_on"] for p in points), 1.0) * 1.1
    axis.plot([0, top], [0, top], color="grey", lw=0.8)
    axis.set_xlabel("run-on the fitted law predicts (deg)")
    axis.set_ylabel("run-on measured after the close (deg)")
    axis.set_title("Run-on after the close, training conditions, tuning seeds", fontsize=9)
    axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def main() -> None:
    from mmhub.evaluation import evaluate

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=None, help="default outputs/slip; --smoke: a temp dir")
    parser.add_argument("--episodes", type=int, default=100, help="demonstrations per object and variant")
    parser.add_argument("--steps", type=int, default=4000, help="DPM training steps")
    parser.add_argument("--trials", type=int, default=10, help="trials per object in the final evaluation")
    parser.add_argument("--search-trials", type=int, default=5, help="trials per condition and lookahead")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--resume", action="store_true", help="keep every finished step's outputs still current"
    )
    parser.add_argument("--smoke", action="store_true", help="every step on tiny data (sets the counts)")
    args = parser.parse_args()
    if args.smoke:
        vars(args).update(SMOKE)
    out = args.out or (Path(tempfile.mkdtemp(prefix="mmhub-slip-")) if args.smoke else Path("outputs/slip"))
    out.mkdir(parents=True, exist_ok=True)
    lookaheads, trial = (SMOKE_LOOKAHEADS, SMOKE_TRIAL) if args.smoke else (LOOKAHEADS, {})
    training = {"tune_trials": str(args.search_trials)}

    data = collect_data(out / "data" / "train", args.episodes)
    runs = train_runs(data, out, args.steps, training)
    if not kept(args.resume, out / "offline" / "metrics.json"):  # the network's, whatever the search
        evaluate(runs["dpm"], out / "offline", dataset=data)
    curve_file = out / "lookahead.json"
    if kept(args.resume, curve_file, runs["dpm"]):
        best, curve = (json.loads(curve_file.read_text())[k] for k in ("chosen", "curve"))
    else:
        best, curve = lookahead_curve(runs["dpm"], args.search_trials, lookaheads, trial)
        curve_file.write_text(json.dumps({"chosen": best, "curve": curve}, indent=2))
    _plot_curve(curve, "lookahead", best, "lookahead l (steps of 10 ms)", out / "lookahead.png")
    fits = {name: latest_tuning(run) for name, run in runs.items()}
    _plot_run_on(runs["dpm"], fits["dpm"][0], out / "run_on.png")

    if args.smoke:  # the suite runs every object unless one is named
        trial = {**trial, "object": TRAINING_OBJECTS[0]}
    for name, run in runs.items():
        for variant, options in VARIANTS.items():
            target = out / "objects" / name / variant
            if not kept(args.resume, target / "metrics.json", run):
                evaluate(
                    run,
                    target,
                    env="slip",
                    episodes=args.trials,
                    env_options={"target": TARGET, **options, **trial},
                    workers=args.workers,
                )
    _summary(out, runs, best, curve, fits, args.trials)


def _offset_table(per_object: dict) -> list[str]:
    lines = ["| object | mean | std | mean abs | within 8 deg |", "|---|---|---|---|---|"]
    lines += [
        f"| {i} | {m['mean_offset_deg']:+.1f} | {m['std_deg']:.1f} | {m['mean_abs_offset_deg']:.1f} | "
        f"{m['successes']}/{m['trials']} |"
        for i, m in per_object.items()
    ]
    return lines


def _goal_counts(per_object: dict) -> tuple[list[int], list[int], int, int]:
    """The issue's goals on one table: objects whose mean is within +-5 deg, those of them unseen in
    training, and trials within tolerance (and held) out of all."""
    ok = [int(i) for i, m in per_object.items() if abs(m["mean_offset_deg"]) <= MEAN_GOAL_DEG]
    unseen = [i for i in ok if i not in TRAINING_OBJECTS]
    within = sum(m["successes"] for m in per_object.values())
    return ok, unseen, within, sum(m["trials"] for m in per_object.values())


def _overview(per_run: dict[tuple[str, str], dict]) -> list[str]:
    """One row per run and variant: every object's mean offset (std), and the three goals' counts."""
    from mmhub.envs.slip.suite import TOLERANCE

    objects = list(next(iter(per_run.values())))
    lines = [
        "| run, variant | " + " | ".join(objects) + f" | objects within +-5 (unseen) | trials within "
        f"+-{TOLERANCE:.0f} |",
        "|---" * (len(objects) + 3) + "|",
    ]
    for (name, variant), per_object in per_run.items():
        ok, unseen, within, total = _goal_counts(per_object)
        cells = [f"{m['mean_offset_deg']:+.1f} ({m['std_deg']:.1f})" for m in per_object.values()]
        lines.append(
            f"| `{name}`, {variant} | "
            + " | ".join(cells)
            + f" | {len(ok)} ({len(unseen)}) | {within}/{total} |"
        )
    return lines


def _summary(out: Path, runs: dict, best: int, curve: list[dict], fits: dict, trials: int) -> None:
    from mmhub.envs.slip.suite import TOLERANCE

    from mmhub.policy import load_config

    offline = json.loads((out / "offline" / "metrics.json").read_text())["offline"]
    lines = ["# Slip control with the DPM", ""]
    lines += [
        f"Tuning (the run-on fit inside `mmhub train dpm`, the lookahead curve) ran on seeds "
        f"{TUNING_SEED:,}+ ({seed_range(TUNING_SEED)} range); every table of final angles on "
        f"{EVAL_SEED:,}-{EVAL_SEED + trials - 1:,} per object ({seed_range(EVAL_SEED)} range).",
        "",
    ]
    per_run = {
        (name, variant): json.loads((out / "objects" / name / variant / "metrics.json").read_text())[
            "per_object"
        ]
        for name in runs
        for variant in VARIANTS
    }
    lines += [
        "",
        "## Final angle - 90 per object: mean (std), deg",
        "",
        *_overview(per_run),
        "",
        *[f"- `{name}`: trained on {TRAINED_ON[name]}" for name in runs],
        "",
        "## Offline (test split of `dpm`)",
        "",
    ]
    lines += [
        f"- {k}: {v:.3g}" if isinstance(v, float) else f"- {k}: {v}"
        for k, v in offline.items()
        if k != "episodes"
    ]
    lines += ["", "## Run-on law (`mmhub train dpm`, each run's training conditions)", ""]
    lines += [
        "| run | velocity | closes | run-on at 200 deg/s, 10 N (deg) | force exponent | RMS error of "
        "log run-on |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| `{name}` | {f['velocity_source']} | {f['closes']} | {f['run_on']:.2f} | "
        f"{f['run_on_force_exponent']:.2f} | "
        + (f"{f['rms_log_error']:.2f} |" if f["rms_log_error"] is not None else "- |")
        for name, (run_fits, _) in fits.items()
        for f in run_fits
    ]
    lines += [
        "",
        "| run | candidate | velocity | trials | mean offset | mean abs offset | within 8 deg |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| `{name}` | {'no run-on' if float(c['run_on']) == 0 else 'fitted law'}"
        f"{' (chosen)' if c['chosen'] else ''} | {c['velocity_source']} | {c['trials']} | "
        f"{c['mean_offset_deg']:+.1f} | {c['mean_abs_offset_deg']:.1f} | {100 * c['within_tolerance']:.0f}% |"
        for name, (_, candidates) in fits.items()
        for c in candidates
    ]
    default = load_config(runs["dpm"]).lookahead
    lines += ["", f"## Lookahead curve (best l = {best}; the runs use l = {default})", ""]
    lines += ["| l | trials | mean offset | mean abs offset | within 8 deg |", "|---|---|---|---|---|"]
    lines += [
        f"| {c['lookahead']} | {c['trials']} | {c['mean_offset_deg']:+.1f} | "
        f"{c['mean_abs_offset_deg']:.1f} | {100 * c['within_tolerance']:.0f}% |"
        for c in curve
    ]
    for name in runs:
        config = load_config(runs[name])
        lines += [
            "",
            f"## `{name}`: trained on {TRAINED_ON[name]}; run-on {config.run_on:.2f} deg at 200 deg/s "
            f"and 10 N, (v / 200)^{config.run_on_velocity_exponent:g} (f / 10)^"
            f"{config.run_on_force_exponent:.2f}, {config.velocity_source} velocity",
        ]
        for variant in VARIANTS:
            per_object = per_run[name, variant]
            ok, unseen, within, total = _goal_counts(per_object)
            lines += ["", f"### {variant}: final angle - 90 per object", "", *_offset_table(per_object), ""]
            lines += [
                f"Mean within +-5 deg: {len(ok)} of {len(per_object)} objects ({len(unseen)} unseen); "
                f"within +-{TOLERANCE:.0f}: "
                f"{sum(abs(m['mean_offset_deg']) <= TOLERANCE for m in per_object.values())} objects; "
                f"trials within +-{TOLERANCE:.0f} and held: {within}/{total}."
            ]
    lines += ["", "![lookahead](lookahead.png)"]
    lines += ["", "![run-on](run_on.png)"] if (out / "run_on.png").exists() else []
    (out / "report.md").write_text("\n".join(lines) + "\n")
    print(f"summary written to {out / 'report.md'}")


if __name__ == "__main__":
    main()
