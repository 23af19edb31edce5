"""The research's Table 3.1 on the insertion suite: BIP, ProMP and BC, closed loop, 30 attempts a row,
extended by one row per disturbance (a partner's hand on the bracket) for the main models.

Collects the demonstrations it needs (10 teleop / kinesthetic demos from the fixed start, then 7,
or 3, more from varied starts: `collect --append --variation`), fits or trains every model with
`mmhub train`, rolls each row out in parallel on the reporting seeds (EVAL_SEED on; `--tune` also
searches BIP's admittance gain x lookahead and the kinesthetic lookahead on the tuning seeds;
`--resume` reuses the rollout chunks an interrupted run finished), and writes metrics.json,
report.md and report.html with the table, the partner's grip force through every disturbed
rollout, the phase tracking error on held-out demos, the temporal and spatial conditioning plots
and the filter-update timing against a dense-covariance reference:

    .venv/bin/python scripts/eval_insertion_table.py --attempts 30 --out outputs/bip
    .venv/bin/python scripts/eval_insertion_table.py --disturb hold@60:40 --out outputs/held  # all rows held
    .venv/bin/python scripts/eval_insertion_table.py --smoke --out /tmp/table   # same path, minutes
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
from mmhub.policies.bip.analysis import contact_wrench, filter_timing, phase_runs, spatial_samples

from mmhub.collect import collect_batches
from mmhub.evaluation import EVAL_SEED, SEED_SPAN, TUNING_SEED, RolloutResult, rollout
from mmhub.parallel import progress_map, single_thread_torch
from mmhub.policy import load_policy
from mmhub.reports import Report, Table, plt, write_report
from mmhub.training import train

NO_FT = '["joints", "tcp", "object"]'
KINESTHETIC = {"lookahead_steps": "12"}  # what --tune chose for the kinesthetic models (KINESTHETIC_GRID)
BC_INPUTS = '["observation.joints", "observation.tcp", "observation.environment_state", "observation.wrench"]'
# name: (family, dataset, where, overrides)
MODELS = {
    "bip_teleop_ft_10": ("bip", "teleop17", {"variation": "false"}, {}),
    "bip_teleop_ft_13": ("bip", "teleop13", None, {}),
    "bip_teleop_ft_17": ("bip", "teleop17", None, {}),
    "bip_teleop_noft_10": ("bip", "teleop17", {"variation": "false"}, {"observed": NO_FT}),
    "bip_teleop_noft_17": ("bip", "teleop17", None, {"observed": NO_FT}),
    "bip_kin_10": ("bip", "kin17", {"variation": "false"}, {"observed": NO_FT, **KINESTHETIC}),
    "bip_kin_17": ("bip", "kin17", None, {"observed": NO_FT, **KINESTHETIC}),
    # not a table row: R for the wrench as the basis fit says (x1), to show what F/T conditioning does
    "bip_teleop_ft_17_wrench_x1": ("bip", "teleop17", None, {"modality_noise": '{"wrench": 1.0}'}),
    "promp_teleop_ft_10": ("promp", "teleop17", {"variation": "false"}, {}),
    "promp_teleop_ft_17": ("promp", "teleop17", None, {}),
    "bc_teleop_ft_17": ("bc", "teleop17", None, {"input_features": BC_INPUTS, "steps": "3000"}),
}
# (model, modality, F/T, extended data, varied start, research success %)
ROWS = [
    ("bip_teleop_ft_13", "teleop", True, "+3", True, 53.3),
    ("bip_teleop_ft_17", "teleop", True, "+7", True, 90.0),
    ("bip_teleop_ft_17", "teleop", True, "+7", False, 93.3),
    ("bip_teleop_ft_10", "teleop", True, "-", True, 20.0),
    ("bip_teleop_ft_10", "teleop", True, "-", False, 90.0),
    ("bip_teleop_noft_17", "teleop", False, "+7", True, 70.0),
    ("bip_teleop_noft_17", "teleop", False, "+7", False, 100.0),
    ("bip_teleop_noft_10", "teleop", False, "-", True, 13.3),
    ("bip_teleop_noft_10", "teleop", False, "-", False, 100.0),
    ("bip_kin_17", "kinesthetic", False, "+7", True, 73.3),
    ("bip_kin_17", "kinesthetic", False, "+7", False, 100.0),
    ("bip_kin_10", "kinesthetic", False, "-", True, 0.0),
    ("bip_kin_10", "kinesthetic", False, "-", False, 100.0),
    ("promp_teleop_ft_10", "teleop", True, "-", False, 33.3),
    ("promp_teleop_ft_17", "teleop", True, "+7", True, 20.0),
    ("bc_teleop_ft_17", "teleop", True, "+7", True, 0.0),
]
# the extended rows: the main models under each kind of disturbance, varied start (KIND@STEP:DURATION
# in control steps; the demonstrations carry the bracket over the pegs in steps 20-120)
DISTURBANCES = {
    "held 2 s": "hold@60:40",
    "pulled back 1.5 s": "pull_back@60:30",
    "slowed 3 s": "slow@40:60",
    "hurried 1.5 s": "fast@40:30",
}
DISTURBED_MODELS = ("bip_teleop_ft_17", "promp_teleop_ft_17", "bc_teleop_ft_17")
TELEOP, KINESTHETIC = {"modality": "teleop"}, {"modality": "kinesthetic"}
# dataset: (seed, [(episodes once this batch is in, collect options)]), built by `collect_batches`
DATASETS = {
    "teleop17": (0, [(10, TELEOP), (17, {**TELEOP, "variation": True})]),
    "teleop13": (0, [(10, TELEOP), (13, {**TELEOP, "variation": True})]),
    "kin17": (0, [(10, KINESTHETIC), (17, {**KINESTHETIC, "variation": True})]),
    "heldout": (7, [(3, TELEOP), (6, {**TELEOP, "variation": True})]),
}
# --smoke: every dataset is one of 2 fixed + 1 varied kinesthetic demos (the shortest), one
# attempt per row cut off after a few steps, and short analyses: the whole pipeline in minutes
SMOKE_BATCHES = [(2, KINESTHETIC), (3, {**KINESTHETIC, "variation": True})]
SMOKE_ROWS = (2, 14, 16)  # the headline BIP row, a ProMP row and the BC row
SMOKE_MAX_STEPS = 3
SMOKE_TRAIN_STEPS = 20
CHUNK = 10  # consecutive seeds per worker job: one policy load and one environment each


# BIP's tuned defaults, searched on the tuning seeds (--tune): phase admittance gain x its speed cap
# (anti-windup), at the observation noise x100 and lookahead 2 that earlier grids on these seeds
# chose (noise {10, 100, 1000} x lookahead {0, 2} without admittance; then gain {0, 2.5e-4, 5e-4,
# 1e-3} x lookahead {0, 2}, 6 seeds: lookahead 2 won at every gain but 5e-4, where it lost by one)
TELEOP_GRID = [
    {"admittance_gain": "0"},
    *(
        {"admittance_gain": gain, "admittance_max_speedup": cap}
        for gain in ("2.5e-4", "5e-4", "1e-3")
        for cap in ("0", "2", "3")
    ),
]
# ... and the kinesthetic models' lookahead: commands recorded while a hand guides the arms do not
# lead the joints as a space mouse's do, so read at the phase they barely move the compliant arms
KINESTHETIC_GRID = [{"lookahead_steps": lookahead} for lookahead in ("2", "6", "12", "18")]
# model: (grid, conditions as (label, varied start, disturbance)); the first condition ranks first
TUNING = {
    "bip_teleop_ft_17": (
        TELEOP_GRID,
        [("undisturbed", True, ""), *[(label, True, spec) for label, spec in DISTURBANCES.items()]],
    ),
    "bip_kin_17": (KINESTHETIC_GRID, [("fixed start", False, ""), ("varied start", True, "")]),
}


KEPT_INFO = ("peak_force", "force_stop", "force_trace")  # what the table and figures read of a rollout


def attempts(job: tuple[str, bool, str, int, int, int | None, dict | None, str]) -> list[RolloutResult]:
    """A chunk of consecutive seeds of one row: one policy, one environment. Its results are kept
    in the `cache` folder, where `--resume` finds a chunk that an interrupted run finished with
    the same policy configuration."""
    run, varied, disturb, first_seed, count, max_steps, overrides, cache = job
    policy = load_policy(run, overrides)
    described = json.dumps([job[1:-1], policy.config.to_dict()], sort_keys=True, default=str)
    path = Path(cache) / f"{Path(run).name}-{hashlib.sha1(described.encode()).hexdigest()[:16]}.json"
    if path.exists():
        return [
            RolloutResult(**{**entry, "states": np.zeros((0,))}) for entry in json.loads(path.read_text())
        ]
    results = rollout(
        policy,
        "insertion",
        count,
        seed=first_seed,
        max_steps=max_steps,
        progress=False,
        variation=varied,
        disturb=disturb,
    )
    kept = [
        {
            "seed": r.seed,
            "success": r.success,
            "episode_return": r.episode_return,
            "length": r.length,
            "info": {k: r.info[k] for k in KEPT_INFO if k in r.info},
        }
        for r in results
    ]
    path.write_text(json.dumps(kept, default=float))
    return results


def tune(
    report: Report,
    runs: dict[str, Path],
    count: int,
    max_steps: int | None,
    workers: int | None,
    smoke: bool,
    cache: Path,
) -> None:
    """Every TUNING grid on `count` tuning seeds per cell and condition: a table of successes per
    model and the choice (most successes in the first condition, then in all). --smoke: two cells,
    two conditions."""
    cells = [
        (model, overrides, condition)
        for model, (grid, conditions) in TUNING.items()
        for overrides in (grid[:2] if smoke else grid)
        for condition in (conditions[:2] if smoke else conditions)
    ]
    jobs = [
        (str(runs[model]), varied, spec, TUNING_SEED, count, max_steps, overrides, str(cache))
        for model, overrides, (_, varied, spec) in cells
    ]
    results = progress_map(attempts, jobs, workers, "tuning grid", initializer=single_thread_torch)
    wins: dict[str, dict[tuple, dict[str, int]]] = {}
    for (model, overrides, (label, _, _)), chunk in zip(cells, results, strict=True):
        row = wins.setdefault(model, {}).setdefault(tuple(overrides.items()), {})
        row[label] = sum(r.success for r in chunk)
    report.metrics["tuning"] = {}
    for model, by_cell in wins.items():
        best = max(by_cell, key=lambda key: (next(iter(by_cell[key].values())), sum(by_cell[key].values())))
        report.metrics["tuning"][model] = {
            "seeds": [TUNING_SEED, TUNING_SEED + count - 1],
            "grid": [{**dict(key), "successes": row} for key, row in by_cell.items()],
            "chosen": dict(best),
        }
        print(
            f"tuning {model}: chose {dict(best)} from {report.metrics['tuning'][model]['grid']}", flush=True
        )
        first = next(iter(by_cell.values()))
        knobs = list(dict.fromkeys(knob for key in by_cell for knob, _ in key))  # "-": a cell without it
        report.tables.append(
            Table(
                f"Tuning {model} on tuning seeds {TUNING_SEED:,}-{TUNING_SEED + count - 1:,}: successes of "
                f"{count}; chosen: " + ", ".join(f"{knob} {value}" for knob, value in best),
                [*knobs, *first],
                [
                    [dict(key).get(knob, "-") for knob in knobs] + [*row.values()]
                    for key, row in by_cell.items()
                ],
            )
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--attempts", type=int, default=30)
    parser.add_argument(
        "--out", default=None, help="output folder (default outputs/bip; --smoke: a temp dir)"
    )
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument(
        "--disturb",
        default="",
        metavar="KIND@STEP:DURATION[,...]",
        help="run every row of the table under this disturbance (hold, pull_back, slow, fast)",
    )
    parser.add_argument(
        "--tune",
        type=int,
        default=0,
        metavar="N",
        help="also search BIP's TUNING grids on N attempts per cell from the tuning seeds",
    )
    parser.add_argument(
        "--resume", action="store_true", help="reuse the rollout chunks an interrupted run finished"
    )
    parser.add_argument(
        "--smoke", action="store_true", help="the same pipeline on tiny data, 1 attempt a row, in minutes"
    )
    args = parser.parse_args()
    from mmhub.registry import SUITES

    SUITES.get("insertion")().options({"disturb": args.disturb}, "env")  # a bad spec stops us here
    out = Path(args.out or (tempfile.mkdtemp(prefix="mmhub-table-") if args.smoke else "outputs/bip"))
    if args.smoke:
        args.attempts = 1
        shared = collect_batches("insertion", out / "data" / "smoke", SMOKE_BATCHES, workers=args.workers)
        data = dict.fromkeys(DATASETS, shared)
    else:
        data = {
            name: collect_batches("insertion", out / "data" / name, batches, seed=seed, workers=args.workers)
            for name, (seed, batches) in DATASETS.items()
        }
    cache = out / "attempts"  # one file per finished chunk of rollouts (--resume)
    if cache.exists() and not args.resume:
        shutil.rmtree(cache)
    cache.mkdir(parents=True, exist_ok=True)
    runs = {}
    for name, (family, dataset, where, overrides) in MODELS.items():
        runs[name] = out / "runs" / name
        if args.smoke and "steps" in overrides:
            overrides = {**overrides, "steps": str(SMOKE_TRAIN_STEPS)}
        if not (runs[name] / "model.safetensors").exists():
            train(family, data[dataset], runs[name], overrides=overrides, where=where)

    table_rows = [
        (i, (*row, args.disturb)) for i, row in enumerate(ROWS, start=1) if not args.smoke or i in SMOKE_ROWS
    ]
    if not args.disturb:  # the extended rows: the main models under each disturbance, varied start
        models = DISTURBED_MODELS[:1] if args.smoke else DISTURBED_MODELS
        specs = list(DISTURBANCES.values())[: 1 if args.smoke else None]
        disturbed = [(model, spec) for spec in specs for model in models]
        for i, (model, spec) in enumerate(disturbed, start=len(ROWS) + 1):
            table_rows.append((i, (model, "teleop", True, "+7", True, None, spec)))
    max_steps = SMOKE_MAX_STEPS if args.smoke else None  # None: the suite's own limit
    report = Report("Bimanual insertion: BIP vs ProMP vs BC (closed loop, research Table 3.1, extended)")
    if args.tune:  # first, so that a search whose choice is not the shipped default shows it early
        count = 1 if args.smoke else args.tune
        tune(report, runs, count, max_steps, args.workers, args.smoke, cache)
    cells = sorted({(str(runs[m]), varied, spec) for _, (m, _, _, _, varied, _, spec) in table_rows})
    jobs = [
        (run, varied, spec, EVAL_SEED + first, min(CHUNK, args.attempts - first), max_steps, None, str(cache))
        for first in range(0, args.attempts, CHUNK)
        for run, varied, spec in cells
    ]
    chunks = progress_map(attempts, jobs, args.workers, f"attempts x{CHUNK}", initializer=single_thread_torch)
    success: dict[tuple, list] = {}
    for (run, varied, spec, *_), results in zip(jobs, chunks, strict=True):
        success.setdefault((run, varied, spec), []).extend(results)

    rows, details, forces = [], [], {}
    for i, (model, modality, ft, extended, varied, research, spec) in table_rows:
        results = sorted(success[(str(runs[model]), varied, spec)], key=lambda r: r.seed)
        wins = sum(r.success for r in results)
        stops = sum(bool(r.info.get("force_stop")) for r in results)
        rate = 100.0 * wins / len(results)
        rows.append(
            [
                i,
                MODELS[model][0].upper(),
                modality,
                "yes" if ft else "no",
                extended,
                "varied" if varied else "fixed",
                spec or "-",
                f"{wins}/{len(results)}",
                rate,
                stops,
                "-" if research is None else research,
            ]
        )
        if spec:
            forces[f"{MODELS[model][0].upper()}, {spec}"] = results
        details.append(
            {
                "row": i,
                "model": model,
                "varied": varied,
                "disturb": spec,
                "success_rate": rate / 100,
                "force_stops": stops,
                "attempts": [
                    {
                        "seed": r.seed,
                        "success": r.success,
                        "length": r.length,
                        "peak_force": r.info.get("peak_force", 0.0),
                    }
                    for r in results
                ],
            }
        )
    report.tables.append(
        Table(
            f"Task success ({args.attempts} attempts per row, reporting seeds {EVAL_SEED:,}-"
            f"{EVAL_SEED + args.attempts - 1:,}; a force stop = the partner's grip passed the safe force)",
            [
                "#",
                "model",
                "teaching",
                "F/T",
                "extra demos",
                "start",
                "disturbance",
                "successes",
                "success %",
                "force stops",
                "research %",
            ],
            rows,
        )
    )
    report.notes.append(
        f"Rollout seeds: reported rows use {EVAL_SEED:,} on; tuning (`--tune`, the search behind BIP's "
        "shipped admittance gain, its speed cap and the lookahead) uses "
        f"{TUNING_SEED:,}-{TUNING_SEED + SEED_SPAN - 1:,}, which no reported row uses."
    )
    if forces:
        from mmhub.envs.insertion.report import force_figure

        caption = "Partner's grip force in every disturbed rollout (green: success; dashed: safe force)"
        report.add_figure(out, "interaction_force.png", caption, force_figure(forces))
    if args.smoke:
        report.notes.append("--smoke: tiny data and cut-off rollouts; the numbers mean nothing")
    headline = next(d for d in details if d["row"] == 2)
    report.metrics.update({"success_rate": headline["success_rate"], "rows": details})

    # phase tracking on held-out teleop demonstrations
    from mmhub.datasets import FrameTable, WindowedDataset

    tracking = []
    for model in ("bip_teleop_ft_17", "bip_teleop_ft_10", "bip_teleop_noft_17"):
        policy = load_policy(runs[model])
        table = FrameTable(data["heldout"], keys=list(policy.config.windows()))
        metrics = policy.evaluate_offline(WindowedDataset(table, policy.config.windows()))
        tracking.append([model, metrics["phase_tracking_error"], metrics["phase_tracking_error_max"]])
        report.metrics[f"phase_tracking_error_{model}"] = metrics["phase_tracking_error"]
    report.tables.append(
        Table(
            "Phase tracking on 6 held-out teleop demos (3 fixed, 3 varied starts)",
            ["model", "mean |phi_hat - phi_true|", "worst demo"],
            tracking,
        )
    )

    timing = filter_timing(load_policy(runs["bip_teleop_ft_17"]), repeats=5 if args.smoke else 200)
    report.metrics["filter_update_ms"] = timing
    report.tables.append(
        Table(
            "One filter update, all modalities observed",
            ["quantity", "value"],
            [
                ["ensemble members", timing["members"]],
                ["state dims", timing["state_dims"]],
                ["observed dims", timing["observed_dims"]],
                ["ensemble update (ms)", timing["ensemble"]],
                ["dense-covariance reference (ms)", timing["dense"]],
                ["speed-up", timing["dense"] / timing["ensemble"]],
            ],
        )
    )

    shown = {"undisturbed": "", **{f"{label} ({spec})": spec for label, spec in DISTURBANCES.items()}}
    traces = phase_runs(
        load_policy(runs["bip_teleop_ft_17"]), shown, steps=SMOKE_MAX_STEPS if args.smoke else 450
    )
    figure, axis = plt.subplots(figsize=(7, 4))
    for label, phases in traces.items():
        axis.plot(np.arange(len(phases)) / 20.0, phases, label=label)
    axis.set_xlabel("time (s)")
    axis.set_ylabel("estimated phase")
    axis.legend()
    caption = f"Temporal conditioning: estimated phase of BIP teleop F/T +7, seed {EVAL_SEED:,}, varied start"
    report.add_figure(out, "temporal_conditioning.png", caption, figure)
    report.metrics["phase_traces"] = traces

    phase, paths = (0.02, 20) if args.smoke else (0.55, 200)
    figure, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    contact = contact_wrench(data["teleop17"])
    cases = (
        (None, "tab:blue", "wrenches as read"),
        (contact, "tab:red", "+ the wrench of a peg-top contact"),
    )
    for axis, model in zip(axes, ("bip_teleop_ft_17", "bip_teleop_ft_17_wrench_x1"), strict=True):
        for offset, colour, label in cases:
            samples = spatial_samples(load_policy(runs[model]), offset, phase=phase, samples=paths)
            key = f"spatial_final_mean_{model}_{'contact' if offset is not None else 'plain'}"
            report.metrics[key] = samples[:, -1].mean(axis=0).tolist()
            for path in samples:
                axis.plot(path[:, 0], path[:, 2], color=colour, alpha=0.05)
            axis.plot([], [], color=colour, label=label)
        axis.set_title(model)
        axis.set_xlabel("bracket x (m)")
    axes[0].set_ylabel("bracket z (m)")
    axes[0].legend()
    caption = (
        f"Spatial conditioning: {paths} predicted bracket trajectories from phase {phase}, "
        "with and without a contact"
    )
    report.add_figure(out, "spatial_conditioning.png", caption, figure)
    print(write_report(report, out))
    print(json.dumps({"table": rows, "timing_ms": timing}, indent=1, default=str))


if __name__ == "__main__":
    main()
