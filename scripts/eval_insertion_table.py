"""The research's Table 3.1 on the insertion suite: BIP, ProMP and BC, closed loop, 30 attempts a row.

Collects the demonstrations it needs (10 teleop / kinesthetic demos from the fixed start, then 7,
or 3, more from varied starts: `collect --append --variation`), fits or trains every model with
`mmhub train`, rolls each row out in parallel, and writes metrics.json, report.md and report.html
with the table, the phase tracking error on held-out demos, the temporal and spatial conditioning
plots and the filter-update timing against a dense-covariance reference:

    .venv/bin/python scripts/eval_insertion_table.py --attempts 30 --out outputs/bip
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np
from mmhub.envs import make_env
from mmhub.envs.insertion.env import observation
from tqdm import tqdm

from mmhub.collect import collect
from mmhub.datasets.recorder import read_episode_info
from mmhub.evaluation import EVAL_SEED, rollout
from mmhub.parallel import default_workers
from mmhub.policy import load_policy
from mmhub.reports import Report, Table, plt, write_report
from mmhub.training import train

PULL_STIFFNESS = 200.0  # N/m toward the start: about 20 N at 10 cm, within what the grasp holds
NO_FT = '["joints", "tcp", "object"]'
BC_INPUTS = '["observation.joints", "observation.tcp", "observation.environment_state", "observation.wrench"]'
# name: (family, dataset, where, overrides)
MODELS = {
    "bip_teleop_ft_10": ("bip", "teleop17", {"variation": "false"}, {}),
    "bip_teleop_ft_13": ("bip", "teleop13", None, {}),
    "bip_teleop_ft_17": ("bip", "teleop17", None, {}),
    "bip_teleop_noft_10": ("bip", "teleop17", {"variation": "false"}, {"observed": NO_FT}),
    "bip_teleop_noft_17": ("bip", "teleop17", None, {"observed": NO_FT}),
    "bip_kin_10": ("bip", "kin17", {"variation": "false"}, {"observed": NO_FT}),
    "bip_kin_17": ("bip", "kin17", None, {"observed": NO_FT}),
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
# dataset: [(modality, total episodes after this batch, varied, seed)]
DATASETS = {
    "teleop17": [("teleop", 10, False, 0), ("teleop", 17, True, 0)],
    "teleop13": [("teleop", 10, False, 0), ("teleop", 13, True, 0)],
    "kin17": [("kinesthetic", 10, False, 0), ("kinesthetic", 17, True, 0)],
    "heldout": [("teleop", 3, False, 7), ("teleop", 6, True, 7)],
}


def ensure_dataset(root: Path, batches) -> Path:
    for i, (modality, total, varied, seed) in enumerate(batches):
        have = len(read_episode_info(root)) if root.exists() else 0
        if have < total:
            options = {"modality": modality, **({"variation": True} if varied else {})}
            collect("insertion", total, root, seed=seed, append=i > 0 and have > 0, options=options)
    return root


def attempts(job: tuple[str, bool, int, int]) -> list[tuple[str, bool, int, bool, int]]:
    """A chunk of consecutive seeds of one row: one policy, one environment."""
    import torch

    torch.set_num_threads(1)  # one simulation per core; BC's MLP must not spread over both
    run, varied, first_seed, count = job
    results = rollout(load_policy(run), "insertion", count, seed=first_seed, progress=False, variation=varied)
    return [(run, varied, r.seed, r.success, r.length) for r in results]


def phase_runs(run: Path) -> dict[str, list[float]]:
    """Estimated phase over time: undisturbed, held still at 60 %, pulled back toward the start."""
    policy = load_policy(run)
    traces = {}
    for label in ("undisturbed", "held at 60% (40 steps)", "pulled back at 50% (30 steps)"):
        env = make_env("insertion")
        obs = env.reset(EVAL_SEED)
        policy.reset()
        phases, disturbed = [], False
        for _ in range(450):
            obs = env.step(policy.select_action(obs)).observation
            phase = float(policy.filter.phase.mean())
            phases.append(phase)
            if not disturbed and label.startswith("held") and phase >= 0.6:
                env.hold(steps=40)
                disturbed = True
            if not disturbed and label.startswith("pulled") and phase >= 0.5:
                env.pull_back(steps=30, stiffness=PULL_STIFFNESS)
                disturbed = True
            if env.success():
                break
        traces[label] = phases
        env.close()
    return traces


def contact_wrench(root: Path) -> np.ndarray:
    """The wrench recorded at the hardest peg-top contact of the teleop demos (sensor frames)."""
    from mmhub.datasets import FrameTable

    wrench = FrameTable(root, keys=["observation.wrench"]).columns["observation.wrench"].numpy()
    return wrench[np.argmax(np.abs(wrench[:, 2] + wrench[:, 8]))]


def spatial_samples(run: Path, offset: np.ndarray | None, phase: float = 0.55) -> np.ndarray:
    """200 predicted bracket trajectories from the belief at `phase` of a run, with the wrench
    readings offset by `offset` (the contact a peg top would cause) or as they are."""
    policy = load_policy(run)
    env = make_env("insertion", variation=True)
    obs = env.reset(EVAL_SEED + 7)
    policy.reset()
    while float(policy.filter.phase.mean()) < phase:
        obs = env.step(policy.select_action(obs)).observation
    if offset is not None:
        env.offset_readings(wrench=offset)
    prediction = policy.predict(observation(env.world, images=False), samples=200)
    start, _ = prediction.extras["columns"]["object"]
    env.close()
    return prediction.samples.numpy()[:, :, start : start + 3]


def filter_timing(run: Path, repeats: int = 200) -> dict[str, float]:
    policy = load_policy(run)
    policy.config.observed = ["joints", "tcp", "object", "wrench"]
    policy._filter = None
    env = make_env("insertion")
    obs = env.reset(EVAL_SEED)
    env.close()
    policy.reset()
    y = policy.observed_values(obs)
    results = {}
    for name, update in (
        ("ensemble", lambda: policy.filter.update(y, policy.filter.members.copy())),
        ("dense", lambda: policy.filter.dense_update(y)),
    ):
        update()
        start = time.perf_counter()
        for _ in range(repeats):
            update()
        results[name] = (time.perf_counter() - start) / repeats * 1000
    results["members"] = float(len(policy.filter.members))
    results["state_dims"] = float(policy.filter.members.shape[1])
    results["observed_dims"] = float(len(y))
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--attempts", type=int, default=30)
    parser.add_argument("--out", default="outputs/bip")
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    out = Path(args.out)
    data = {name: ensure_dataset(out / "data" / name, batches) for name, batches in DATASETS.items()}
    runs = {}
    for name, (family, dataset, where, overrides) in MODELS.items():
        runs[name] = out / "runs" / name
        if not (runs[name] / "model.safetensors").exists():
            train(family, data[dataset], runs[name], overrides=overrides, where=where)

    cells = sorted({(str(runs[m]), varied) for m, _, _, _, varied, _ in ROWS})
    chunk = 10
    jobs = [
        (run, varied, EVAL_SEED + first, min(chunk, args.attempts - first))
        for first in range(0, args.attempts, chunk)
        for run, varied in cells
    ]
    outcomes = []
    with mp.get_context("spawn").Pool(args.workers or default_workers()) as pool:
        for batch in tqdm(pool.imap_unordered(attempts, jobs), total=len(jobs), desc=f"attempts x{chunk}"):
            outcomes += batch
    success = {}
    for run, varied, seed, ok, length in outcomes:
        success.setdefault((run, varied), []).append((seed, ok, length))

    report = Report("Bimanual insertion: BIP vs ProMP vs BC (closed loop, research Table 3.1)")
    rows, details = [], []
    for i, (model, modality, ft, extended, varied, research) in enumerate(ROWS, start=1):
        results = success[(str(runs[model]), varied)]
        wins = sum(ok for _, ok, _ in results)
        rate = 100.0 * wins / len(results)
        rows.append(
            [
                i,
                MODELS[model][0].upper(),
                modality,
                "yes" if ft else "no",
                extended,
                "varied" if varied else "fixed",
                f"{wins}/{len(results)}",
                rate,
                research,
            ]
        )
        details.append(
            {
                "row": i,
                "model": model,
                "varied": varied,
                "success_rate": rate / 100,
                "attempts": [{"seed": s, "success": ok, "length": n} for s, ok, n in sorted(results)],
            }
        )
    report.tables.append(
        Table(
            "Task success (30 attempts per row)",
            ["#", "model", "teaching", "F/T", "extra demos", "start", "successes", "success %", "research %"],
            rows,
        )
    )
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

    timing = filter_timing(runs["bip_teleop_ft_17"])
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

    traces = phase_runs(runs["bip_teleop_ft_17"])
    figure, axis = plt.subplots(figsize=(7, 4))
    for label, phases in traces.items():
        axis.plot(np.arange(len(phases)) / 20.0, phases, label=label)
    axis.set_xlabel("time (s)")
    axis.set_ylabel("estimated phase")
    axis.legend()
    report.add_figure(out, "temporal_conditioning.png", "Temporal conditioning: estimated phase", figure)
    report.metrics["phase_traces"] = traces

    figure, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    contact = contact_wrench(data["teleop17"])
    cases = (
        (None, "tab:blue", "wrenches as read"),
        (contact, "tab:red", "+ the wrench of a peg-top contact"),
    )
    for axis, model in zip(axes, ("bip_teleop_ft_17", "bip_teleop_ft_17_wrench_x1"), strict=True):
        for offset, colour, label in cases:
            samples = spatial_samples(runs[model], offset)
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
        "Spatial conditioning: 200 predicted bracket trajectories from phase 0.55, with and without a contact"
    )
    report.add_figure(out, "spatial_conditioning.png", caption, figure)
    print(write_report(report, out))
    print(json.dumps({"table": rows, "timing_ms": timing}, indent=1, default=str))


if __name__ == "__main__":
    main()
