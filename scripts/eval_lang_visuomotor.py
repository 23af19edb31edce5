"""The language visuomotor policy's tables on the tabletop suite (the research's Tables 4.1, 4.2 and
4.3) and its figures: attention over the detected objects, Monte Carlo future trajectories, success
against data size, the training curve.

Trains every model it needs on `--dataset` (`mmhub train lang_visuomotor`, and LeRobot's ACT with
`lerobot-train`), then rolls each row out closed loop on `--scenes` new scenes per sub-task (pick,
pour, and the pick-then-pour sequence; seeds from mmhub's EVAL_SEED, which no collection uses) and
writes metrics.json, report.md and report.html. Resumable: a trained run and a finished cell of
rollouts are kept under --out and reused, so run the same command again to continue.

    .venv/bin/python scripts/eval_lang_visuomotor.py --dataset outputs/tabletop/demos \\
        --detector outputs/runs/detector2 --out outputs/lang_visuomotor --scenes 100 --workers 2
    .venv/bin/python scripts/eval_lang_visuomotor.py --smoke       # the same path on 2 scenes, minutes
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch
from mmhub.envs.tabletop.scoring import COLUMNS, FEATURE_COLUMNS, feature_row, table_row, task_scores
from mmhub.envs.tabletop.suite import IMAGE_SIZE
from mmhub.policies.lang_visuomotor.configuration_lang_visuomotor import ACTION, IMAGE, OBJECTS, STATE, TASK

from mmhub.datasets.loading import FrameTable
from mmhub.evaluation import EVAL_SEED, rollout
from mmhub.policy import load_config, load_policy
from mmhub.reports import Report, Table, plt, write_report
from mmhub.runs import read_metrics, read_run_info, run_seconds
from mmhub.training import train, train_until_finished

SUBTASKS = ("pick", "pour", "sequence")
PRIMITIVE_OFF = {"phase_weight": "0", "smoothness_weight": "0", "progression_weight": "0"}
SIZES = (1 / 8, 1 / 4, 1 / 2)  # of the training episodes, for the data-size curve (and 1: ours_gt)
TRAIN_SHARE, VAL_SHARE = 0.8, 0.1  # the config's default split; smaller runs keep the same val share
# name: the `mmhub train lang_visuomotor` overrides ("detector" in `detections` is the trained one)
MODELS: dict[str, dict[str, str]] = {
    "ours": {"detections": "detector"},
    "ours_gt": {},
    "trj_only": {"attention_weight": "0", **PRIMITIVE_OFF},
    "no_attention_loss": {"attention_weight": "0"},
    "att_trj": dict(PRIMITIVE_OFF),
    "ff_attention": {"attention": "feedforward"},
    "rnn_controller": {"controller": "rnn"},
    "full_rnn": {"attention": "feedforward", "controller": "rnn"},
    **{
        f"size_{f:.3f}": {"split": f"[{TRAIN_SHARE * f}, {VAL_SHARE}, {1 - TRAIN_SHARE * f - VAL_SHARE}]"}
        for f in SIZES
    },
}
ACT = "act"  # LeRobot's ACT, trained by lerobot-train: images and joints, no instruction
ACT_SAVE_EVERY = 250  # steps between its checkpoints: what an interrupted training resumes from
ACT_INPUTS = {
    STATE: {"type": "STATE", "shape": [7]},
    IMAGE: {"type": "VISUAL", "shape": [3, *IMAGE_SIZE]},
}
CONDITIONS = {
    "training words": {"words": "train"},
    "test words": {"words": "test"},
    "free-form": {"words": "free_form"},
    "random light": {"words": "test", "lighting": "random"},
}
GT = "ground-truth detections"
# table: (model, condition, row label); the research's rows, in its order
TABLES = {
    "4.3": [
        ("full_rnn", "test words", f"Full RNN (3-layer LSTM; {GT})"),
        (ACT, "test words", "LeRobot ACT (overview images + joints; no instruction)"),
        ("ours_gt", "test words", f"Our model ({GT})"),
        ("ours", "test words", "Our model (detector)"),
        # the research's public results page scores its 100 novel environments this way; the
        # test-word rows above add words no training sentence had
        ("ours_gt", "training words", f"Our model ({GT}; training synonyms, new scenes)"),
    ],
    "4.1": [
        ("trj_only", "test words", "losses: Trj"),
        ("no_attention_loss", "test words", "losses: Delta, phi, W, Trj (no Att)"),
        ("att_trj", "test words", "losses: Att, Trj"),
        ("ff_attention", "test words", "feed-forward instead of attention"),
        ("rnn_controller", "test words", "RNN controller (next configuration)"),
        *[(f"size_{f:.3f}", "test words", f"{f:.3g} of the training episodes") for f in SIZES],
        ("ours_gt", "test words", "Our model (all losses, all episodes)"),
    ],
    "4.2": [
        ("ours", "free-form", "Free-form sentences (dataset_cards/tabletop_free_form.txt; detector)"),
        ("ours", "random light", "Random illumination (detector as trained)"),
        ("ours_gt", "random light", f"Random illumination ({GT})"),
        ("ours", "test words", "Our model (detector)"),
    ],
}
TITLES = {
    "4.3": "Table 4.3 shape: against the baselines (closed loop, test words unless the row says)",
    "4.1": f"Table 4.1 shape: ablations of losses, structure and data size (closed loop, test words, {GT})",
    "4.2": "Table 4.2 shape: new sentences and changes of illumination (closed loop)",
}
SMOKE_MODELS = ("ours", "ours_gt", "full_rnn", f"size_{SIZES[-1]:.3f}", ACT)
# the grounding table's word sets: the conditions that change only the words
GROUNDING_WORDS = {c["words"]: name for name, c in CONDITIONS.items() if set(c) == {"words"}}
MAE_EPISODES = 40  # held-out demonstrations for the joint error against the demonstration


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", help="a tabletop demonstration dataset (mmhub collect tabletop)")
    parser.add_argument("--detector", help="a trained tabletop detector run (detections=detector rows)")
    parser.add_argument("--out", default=None, help="output folder (default outputs/lang_visuomotor)")
    parser.add_argument("--scenes", type=int, default=100, help="new scenes per sub-task and row")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument(
        "--grounding-scenes", type=int, default=500, help="new scenes per word set for the grounding table"
    )
    parser.add_argument("--act-steps", type=int, default=3000, help="lerobot-train steps for ACT")
    parser.add_argument("--tables", nargs="+", default=list(TABLES), choices=list(TABLES))
    parser.add_argument(
        "--models", nargs="+", choices=[*MODELS, ACT], help="only the rows of these models (default: all)"
    )
    parser.add_argument("--smoke", action="store_true", help="2 scenes, a few steps: the code path")
    args = parser.parse_args()
    args.workers = args.workers or os.cpu_count()
    out = Path(
        args.out or (tempfile.mkdtemp(prefix="mmhub-lang-") if args.smoke else "outputs/lang_visuomotor")
    )
    out.mkdir(parents=True, exist_ok=True)
    max_steps, train_steps = (3, "4") if args.smoke else (None, None)
    if args.smoke:
        args.scenes, args.act_steps, args.grounding_scenes = 1, 2, 2
        args.dataset, args.detector = smoke_inputs(out / "smoke")
    chosen = set(SMOKE_MODELS if args.smoke else args.models or [*MODELS, ACT])
    rows = {t: [r for r in TABLES[t] if r[0] in chosen] for t in args.tables}
    needed = sorted({m for table in rows.values() for m, _, _ in table})
    detected = [m for m in needed if MODELS.get(m, {}).get("detections") == "detector"]
    if not args.dataset:
        parser.error("--dataset is required (or --smoke)")
    if detected and not args.detector:
        parser.error(f"--detector is required for the rows of {', '.join(detected)} (or leave them out)")
    runs = {m: train_model(m, args, out, train_steps) for m in needed}

    report = Report("Language visuomotor policy on the tabletop suite (the research's Tables 4.1-4.3)")
    report.notes += [
        f"Training data: {args.dataset}. Every row: {args.scenes} new scenes per sub-task "
        f"(seeds {EVAL_SEED:,}+, never collected), closed loop, success by the suite's predicates.",
        "MAE: joint error (rad) on up to "
        f"{MAE_EPISODES} of the run's held-out test-split demonstrations, the policy fed each "
        "demonstrated state as acting feeds it (the research's GT mode; a free-running policy reads "
        "only the start joints and the gripper opening, so this is its generated trajectory's error).",
    ]
    if args.smoke:
        report.notes.append("--smoke: tiny data, cut-off rollouts; the numbers mean nothing")
    cells: dict[tuple[str, str], dict] = {}
    for table, entries in rows.items():
        if not entries:
            continue
        body, features = [], []
        for model, condition, label in entries:
            if (model, condition) not in cells:
                cells[model, condition] = evaluate_cell(runs[model], model, condition, args, out, max_steps)
            scores = cells[model, condition]
            body.append([label, *table_row(scores), mae_cell(runs[model], model)])
            features.append([label, *feature_row(scores)])
        report.tables.append(Table(TITLES[table], ["row", *COLUMNS, "MAE"], body))
        report.tables.append(
            Table(
                f"Table {table}: pour success by the features naming the bowl",
                ["row", *FEATURE_COLUMNS],
                features,
            )
        )
    grounding_tables(report, {m: runs[m] for m in needed if m != ACT}, args, out)
    report.metrics["cells"] = {f"{m} | {c}": s for (m, c), s in cells.items()}
    report.metrics["training"] = {m: training_summary(runs[m]) for m in needed if m != ACT}
    figures(report, runs, cells, args, out)
    print(write_report(report, out))


# --- training ------------------------------------------------------------------------------------
def train_model(model: str, args, out: Path, steps: str | None) -> Path:
    """The model's run folder under --out, trained unless it is finished (an interrupted run
    resumes from its last checkpoint). Runs may also be trained beforehand with `mmhub train
    lang_visuomotor --out OUT/runs/NAME` and MODELS[NAME]'s --set overrides, e.g. in parallel."""
    run = out / "runs" / model
    if model == ACT:
        return train_act(Path(args.dataset), run, args.act_steps)
    overrides = dict(MODELS[model])
    if overrides.get("detections") == "detector":
        overrides["detector_run"] = str(args.detector)
    if steps:
        overrides.update(steps=steps, eval_every=steps)
    return train_until_finished("lang_visuomotor", args.dataset, run, overrides)


def train_act(dataset: Path, run: Path, steps: int) -> Path:
    """LeRobot's ACT through its own training script on the same dataset (its defaults but for a
    CPU-sized model; it reads the overview images and the joints, and has no language input). An
    interrupted training resumes from its last checkpoint (lerobot-train --resume)."""
    last = run / "checkpoints" / "last"
    step_file = last / "training_state" / "training_step.json"
    done = json.loads(step_file.read_text())["step"] if step_file.exists() else 0
    if done >= steps:
        return run
    executable = str(Path(sys.executable).with_name("lerobot-train"))
    if done:  # the run's own train_config.json carries every setting below but the budget
        config = last / "pretrained_model" / "train_config.json"
        command = [executable, f"--config_path={config}", "--resume=true", f"--steps={steps}"]
    else:
        command = [
            executable,
            f"--dataset.repo_id=local/{dataset.name}",
            f"--dataset.root={dataset}",
            "--dataset.video_backend=pyav",
            "--policy.type=act",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            # the joints and the camera only: by default ACT would also read the objects' true poses
            f"--policy.input_features={json.dumps(ACT_INPUTS)}",
            "--policy.pretrained_backbone_weights=null",  # nothing downloaded: the ResNet trains from scratch
            "--policy.chunk_size=20",
            "--policy.n_action_steps=20",
            f"--steps={steps}",
            "--batch_size=8",
            "--num_workers=0",
            "--log_freq=100",
            "--eval_freq=0",
            f"--save_freq={ACT_SAVE_EVERY}",
            f"--output_dir={run}",
            "--wandb.enable=false",
        ]
    subprocess.run(command, check=True, env={**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled"})
    return run


def training_summary(run: Path) -> dict:
    info = read_run_info(run)
    val = [r for r in read_metrics(run) if r.get("split") == "val"]
    return {
        "train_seconds": run_seconds(run),
        "train_episodes": len(info.get("splits", {}).get("train", [])),
        "best_val_loss": min((r["loss"] for r in val), default=None),
        "steps": val[-1]["step"] if val else 0,
    }


# --- evaluation ----------------------------------------------------------------------------------
def evaluate_cell(run: Path, model: str, condition: str, args, out: Path, max_steps: int | None) -> dict:
    """The Table 4.3 columns of one row: the first `--scenes` rollouts of each sub-task. Each
    sub-task's rollouts are kept in a file of their own, and only the scenes it lacks are rolled
    out (so a larger --scenes extends a cell instead of starting it again)."""
    results = []
    for subtask in SUBTASKS:
        path = out / "rollouts" / f"{model}__{condition.replace(' ', '_')}__{subtask}.json"
        records = json.loads(path.read_text()) if path.exists() else []
        if len(records) < args.scenes:
            done = rollout(
                run,
                "tabletop",
                args.scenes - len(records),
                seed=EVAL_SEED + len(records),
                workers=args.workers,
                max_steps=max_steps,
                subtask=subtask,
                **CONDITIONS[condition],
            )
            records += [
                {
                    "seed": r.seed,
                    "success": bool(r.success),
                    "length": r.length,
                    "task": r.task,
                    "info": r.info,
                }
                for r in done
            ]
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(records, indent=1, default=_plain))
        results += [(subtask, r["success"], r["info"]) for r in records[: args.scenes]]
    return task_scores(results)


def _plain(value):
    return value.item() if hasattr(value, "item") else str(value)


def mae_cell(run: Path, model: str) -> str:
    if model == ACT:
        return "-"  # it would need every frame's image decoded; its closed-loop rows say enough
    value = demonstration_mae(run)
    return f"{value:.3f}"


def demonstration_mae(run: Path) -> float:
    """Mean absolute joint error (rad) of the policy's actions against the demonstration's, each
    demonstrated state fed as acting feeds it, on the run's held-out test-split episodes (the
    research's "GT" mode; free running reads only the start joints and the gripper opening)."""
    cache = run / "demonstration_mae.json"
    if cache.exists():
        return json.loads(cache.read_text())["mae"]
    policy = load_policy(run)
    info = read_run_info(run)
    episodes = info["splits"]["test"][:MAE_EPISODES]
    table = FrameTable(info["dataset"], keys=[STATE, ACTION, OBJECTS])
    errors = []
    with torch.no_grad():
        for episode in episodes:
            frames = table.episode_frames(episode)
            policy.reset()
            first = {TASK: table.task(frames.start), OBJECTS: table.columns[OBJECTS][frames.start].numpy()}
            if policy.config.detections == "detector":
                first[IMAGE] = table.episode_images(IMAGE, episode, [0])[0]
            for frame in frames:
                action = policy.select_action({**first, STATE: table.columns[STATE][frame].numpy()})
                errors.append(np.abs(action[:6] - table.columns[ACTION][frame, :6].numpy()))
    mae = float(np.mean(errors)) if errors else float("nan")
    cache.write_text(json.dumps({"mae": mae, "episodes": len(episodes)}))
    return mae


# --- grounding -----------------------------------------------------------------------------------
def grounding_tables(report: Report, runs: dict[str, Path], args, out: Path) -> None:
    """Which object each model's attention picks, without acting: on the first frame of
    `--grounding-scenes` new scenes per word set, the scene's pick and pour instructions. It
    separates reading the sentence from executing it: a closed-loop failure on a correctly
    grounded target is the controller's."""
    from mmhub.envs.tabletop.language import TEST
    from mmhub.envs.tabletop.objects import COLOURS, SHAPES
    from mmhub.envs.tabletop.objects import SIZES as OBJECT_SIZES

    # the words that name an object (the verbs and amounts do not say which one)
    test_words = sorted(w for feature in (*COLOURS, *OBJECT_SIZES, *SHAPES) for w in TEST[feature])
    body, by_word, metrics, ceilings = [], [], {}, {}
    for model, run in runs.items():
        config = load_config(run)
        if config.attention != "gated":
            continue  # a feed-forward model has no attention to read
        records = {}
        for words in GROUNDING_WORDS:
            records[words] = grounding_records(run, model, words, args.grounding_scenes, out)
        body.append([model, *map(_share, grounding_means(records, "correct"))])
        if config.detections == "detector":  # a miss of the detector, or a misread sentence
            body.append(
                [f"{model}: the target among the detections", *map(_share, grounding_means(records, "found"))]
            )
            body.append(
                [f"{model}: the peak on it, where detected", *map(_share, grounding_means(records, "read"))]
            )
        # what the vocabulary allows, the same for every model that reads as many GloVe rows; not a
        # strict bound: three training colour words are unknown too, so a model learns that an
        # unknown word is one of their colours
        ceilings.setdefault(config.vocabulary_size, grounding_means(records, "ceiling"))
        row = [model]
        for word in test_words:
            hits = [r["correct"] for r in records["test"] if word in r["text"].split()]
            row.append(f"{np.mean(hits):.2f} ({len(hits)})" if hits else "-")
        by_word.append(row)
        metrics[model] = records
    body += [
        [
            f"{size:,} words, if an unknown word said nothing: 1 / the objects the others leave",
            *map(_share, means),
        ]
        for size, means in ceilings.items()
    ]
    columns = [f"{s} ({label})" for label in GROUNDING_WORDS.values() for s in ("pick", "pour")]
    report.tables.append(
        Table(
            f"Grounding: the attention's peak on the target, first frames of {args.grounding_scenes} "
            f"new scenes per word set (seeds {EVAL_SEED:,}+, no acting)",
            ["model", *columns],
            body,
        )
    )
    report.tables.append(
        Table(
            "Grounding by test word (pick and pour sentences holding it; count)",
            ["model", *test_words],
            by_word,
        )
    )
    report.metrics["grounding"] = {
        model: {words: float(np.mean([r["correct"] for r in rs])) for words, rs in records.items()}
        for model, records in metrics.items()
    }
    report.metrics["grounding_ceiling"] = {
        f"{size} words": dict(zip(columns, means, strict=True)) for size, means in ceilings.items()
    }


def grounding_means(records: dict[str, list[dict]], key: str) -> list[float | None]:
    """The mean of `key` over each word set's pick and over its pour records (None: no record has it)."""
    means = []
    for words in GROUNDING_WORDS:
        for subtask in ("pick", "pour"):
            values = [r[key] for r in records[words] if r["subtask"] == subtask and key in r]
            means.append(float(np.mean(values)) if values else None)
    return means


def _share(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def grounding_records(run: Path, model: str, words: str, scenes: int, out: Path) -> list[dict]:
    """Per new scene its pick and pour instruction and whether the attention's peak is the target's
    candidate (for a detector, the detection that overlaps the true target; a missed target counts
    as wrong): `found` whether there is such a candidate, and where there is, `read` whether the
    peak is on it. Cached under --out per model and word set; extended when --grounding-scenes grows."""
    from mmhub.envs.tabletop.language import readable_matches
    from mmhub.policies.lang_visuomotor.processor_lang_visuomotor import attention_label
    from tqdm import tqdm

    from mmhub.registry import SUITES

    path = out / "grounding" / f"{model}__{words}.json"
    records = json.loads(path.read_text()) if path.exists() else []
    seeds = range(EVAL_SEED + len(records) // 2, EVAL_SEED + scenes)
    if len(seeds):
        policy = load_policy(run)
        render = policy.config.detections == "detector"
        env = SUITES.get("tabletop")().make_env(render=render, subtask="pick", words=words)
        try:
            for seed in tqdm(seeds, desc=f"grounding {model} ({words})", unit="scene"):
                obs = env.reset(seed=seed)
                names = [p.kind.name for p in env.world.placements]
                truth = torch.as_tensor(obs[OBJECTS]).reshape(-1, 5)
                for subtask, target in (("pick", env.plan.cup), ("pour", env.plan.bowl)):
                    text = env.instructions[subtask].text
                    policy.reset()
                    extras = policy.predict({**obs, TASK: text}).extras
                    label = attention_label(extras["detections"].float(), truth, names.index(target.name))
                    correct = label >= 0 and int(extras["attention"].argmax()) == label
                    left = readable_matches(
                        env.instructions[subtask], target, env.world.kinds(), extras["unknown"], words
                    )
                    records.append(
                        {
                            "seed": seed,
                            "subtask": subtask,
                            "text": text,
                            "correct": bool(correct),
                            "ceiling": 1 / len(left),
                            "found": label >= 0,
                            **({"read": bool(correct)} if label >= 0 else {}),
                        }
                    )
        finally:
            env.close()
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(records, indent=1))
    return records[: 2 * scenes]


# --- figures -------------------------------------------------------------------------------------
def figures(report: Report, runs: dict[str, Path], cells: dict, args, out: Path) -> None:
    model = next((m for m in ("ours", "ours_gt") if m in runs), None)  # the detector's, if it ran
    if model:
        attention_figure(report, runs[model], out, model)
        future_figure(report, runs[model], out, args.smoke, model)
        curve_figure(report, runs[model], out, model)
    sizes = [(f, f"size_{f:.3f}") for f in SIZES] + [(1.0, "ours_gt")]
    points = [(f, cells[m, "test words"]) for f, m in sizes if (m, "test words") in cells]
    if len(points) > 1:
        figure, axis = plt.subplots(figsize=(6, 4))
        episodes = [
            training_summary(runs[m])["train_episodes"] for f, m in sizes if (m, "test words") in cells
        ]
        for column in ("Pick", "Pour", "Seq"):
            axis.plot(episodes, [s[column] for _, s in points], marker="o", label=column)
        axis.set_xscale("log")
        axis.set_xlabel("training episodes (sub-tasks)")
        axis.set_ylabel("success rate")
        axis.set_ylim(0, 1.02)
        axis.legend()
        report.add_figure(out, "data_size.png", f"Success against data size ({GT}, test words)", figure)


def _first_scene(subtask: str):
    from mmhub.registry import SUITES

    env = SUITES.get("tabletop")().make_env(render=True, subtask=subtask, words="test")
    return env, env.reset(seed=EVAL_SEED)


def attention_figure(report: Report, run: Path, out: Path, model: str) -> None:
    """The overview image of one new scene with the detector's boxes, and the attention each of a
    few instructions puts on them: the scene's own pick and pour, and pours into its other bowls."""
    from mmhub.envs.tabletop.language import pour_instruction
    from mmhub.envs.tabletop.objects import get_class

    policy = load_policy(run)
    env, obs = _first_scene("pick")
    try:
        kinds = env.world.kinds()
        rng = np.random.default_rng(0)
        texts = [obs[TASK], env.instructions["pour"].text]
        texts += [pour_instruction(b, "little", kinds, rng, "test").text for b in kinds if b.kind == "bowl"][
            :3
        ]
        attention, detections = [], None
        for text in dict.fromkeys(texts):
            policy.reset()
            extras = policy.predict({**obs, TASK: text}).extras
            attention.append((text, extras["attention"].numpy()))
            detections = extras["detections"].numpy()
    finally:
        env.close()
    image = obs[IMAGE]
    figure, (left, right) = plt.subplots(1, 2, figsize=(13, 4.5), gridspec_kw={"width_ratios": [1, 1.3]})
    left.imshow(image)
    h, w = image.shape[:2]
    names = []
    for slot, (cls, y0, x0, y1, x1) in enumerate(detections):
        name = get_class(int(round(cls))).name if cls >= 1 else "-"
        names.append(f"{slot}: {name}")
        if cls >= 1:
            left.add_patch(
                plt.Rectangle((x0 * w, y0 * h), (x1 - x0) * w, (y1 - y0) * h, fill=False, color="w")
            )
            left.text(x0 * w, y0 * h, str(slot), color="w", fontsize=9, va="bottom")
    left.set_axis_off()
    width = 0.8 / len(attention)
    for i, (text, weights) in enumerate(attention):
        right.bar(np.arange(len(weights)) + i * width, weights, width, label=text)
    right.set_xticks(np.arange(len(names)) + 0.4 - width / 2, names, rotation=30, ha="right", fontsize=8)
    right.set_ylabel("attention")
    right.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.25), ncol=2)
    report.add_figure(
        out, "attention.png", "Attention over the detected objects for a few instructions", figure
    )


def future_figure(report: Report, run: Path, out: Path, smoke: bool, model: str) -> None:
    """A closed-loop pick on a new scene; at three points the 250-copy Monte Carlo prediction of the
    remaining trajectory (mean and two standard deviations) against what the robot then did."""
    policy = load_policy(run)
    env, obs = _first_scene("pick")
    policy.reset()
    executed, forecasts = [], []
    limit = 6 if smoke else 300
    marks = {0, limit // 5, 2 * limit // 5} if smoke else {0, 30, 60}
    try:
        for step in range(limit):
            prediction = policy.predict(obs, samples=250 if step in marks else 1)
            if step in marks:
                forecasts.append(
                    (step, prediction.extras["trajectory_mean"], prediction.extras["trajectory_std"])
                )
            result = env.step(prediction.mean.numpy())
            executed.append(obs[STATE][:3])
            obs = result.observation
            if result.done:
                break
    finally:
        env.close()
    executed = np.array(executed)
    figure, axes = plt.subplots(1, 3, figsize=(13, 3.8), sharex=True)
    for joint, axis in enumerate(axes):
        axis.plot(executed[:, joint], color="k", label="executed")
        for step, mean, std in forecasts:
            t = step + np.arange(len(mean))
            axis.plot(t, mean[:, joint], label=f"predicted at step {step}")
            axis.fill_between(
                t, mean[:, joint] - 2 * std[:, joint], mean[:, joint] + 2 * std[:, joint], alpha=0.25
            )
        axis.set_title(["shoulder pan", "shoulder lift", "elbow"][joint])
        axis.set_xlabel("step (20 Hz)")
    axes[0].set_ylabel("rad")
    axes[0].legend(fontsize=7)
    report.add_figure(
        out,
        "future.png",
        f"Predicted future trajectories with their Monte Carlo spread (250 copies, +-2 std; {model})",
        figure,
    )


def curve_figure(report: Report, run: Path, out: Path, model: str) -> None:
    records = read_metrics(run)
    figure, axis = plt.subplots(figsize=(6, 4))
    for split in ("train", "val"):
        points = [(r["step"], r["loss"]) for r in records if r.get("split") == split]
        if points:
            axis.plot(*zip(*points, strict=True), label=split)
    axis.set_xlabel("step")
    axis.set_ylabel("loss")
    axis.set_yscale("log")
    axis.legend()
    seconds = run_seconds(run)
    report.add_figure(
        out,
        "training.png",
        f"Training curve of {model} ({seconds / 60:.0f} min of training on this CPU)",
        figure,
    )


def smoke_inputs(tmp: Path) -> tuple[Path, Path]:
    from mmhub.collect import collect

    data = tmp / "tabletop"
    if not data.exists():
        collect("tabletop", 4, data, seed=0, workers=1, progress=False)
    detector = tmp / "detector"
    if not (detector / "model.safetensors").exists():
        train(
            "detector", data, detector, {"steps": "2", "eval_every": "2", "batch_size": "4"}, progress=False
        )
    return data, detector


if __name__ == "__main__":
    main()
