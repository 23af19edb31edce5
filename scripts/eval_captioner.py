"""The captioner's results: the research's Tables 5.1 and 5.2 and Figs. 5.8 and 5.9.

Trains the rows' models on `--dataset` (`mmhub train captioner`; a run under --out/runs/NAME is
reused, an interrupted one resumes, so rerun to continue):
- `both`, `images`, `joints`: the research's model on both inputs or one of them;
- `transformer`: the baseline (torch.nn.Transformer) on both inputs;
- `unpaired`, `no_paraphrases`, `no_hue`, `no_white_balance`: the research's model on both inputs
  without one of the choices: the research's regions (the first and the last image's as two sets
  rather than each object's two regions side by side), only the recorded description of each
  training episode, the regions' mean colour without its hue, the colours as the light shows them
  (not white-balanced against the table);
- `class_words`: the research's model on both inputs with the class -> word map that names the
  attended region's class in every task (a candidate for the novel pairs);
- with `--detector RUN`: `both_detector`, regions from that trained detector instead of the
  recorded boxes.
Then writes metrics.json, report.md and report.html with:
- the validation table (each run's validation split) and, with `--tune-lighting` / `--tune-pairs`,
  every run on a random-light / held-out-pairs collection from tuning seeds: where the choices are
  made;
- Table 5.1: each row on its run's held-out test split (the collection balances the five tasks):
  the parser's accuracy per described feature, and the COCO caption metrics;
- Table 5.2: the `both` model, and `no_white_balance` and `class_words` where trained, on every
  successful episode of each generalization collection given (light change, rotated objects,
  novel objects, novel object-action pairs);
- Fig. 5.8: 500 Monte Carlo dropout passes over six pick scenes simulated here (seeds from
  7,000,000, which no collection uses): the base case, the same scene rotated (changed motion),
  under a blue light, a mug of another colour, a failed pick that knocks the mug over, and the
  novel mug; per generated word its mean probability and spread;
- Fig. 5.9: the spread of the words stating each feature, per case; and over `--failed-picks`
  scenes, the spread of good picks against failed ones.

    .venv/bin/python scripts/eval_captioner.py --dataset outputs/describe/demos --out outputs/captioner \\
        --lighting outputs/describe/light --rotated outputs/describe/rotated \\
        --novel outputs/describe/novel --pairs outputs/describe/pairs \\
        --tune-lighting outputs/describe/tune_light --tune-pairs outputs/describe/tune_pairs
    .venv/bin/python scripts/eval_captioner.py --smoke      # the same path on a tiny collection, minutes
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from mmhub.envs.describe.language import feature_words, parse
from mmhub.policies.captioner.configuration_captioner import IMAGE, JOINTS, OBJECTS
from mmhub.policies.captioner.evaluation_captioner import COCO_COLUMNS, FEATURE_COLUMNS, caption_metrics

from mmhub.collect import collect
from mmhub.datasets.loading import FrameTable, select_episodes
from mmhub.evaluation import evaluation_samples
from mmhub.policy import load_policy
from mmhub.reports import Report, Table, plt, write_report
from mmhub.runs import read_run_info, run_seconds
from mmhub.training import train_until_finished

# each row names the settings it is compared on: a run under --out/runs is reused whatever its config
CHOSEN = {
    "pair_regions": "true",
    "paraphrases": "20",
    "hue": "true",
    "steps": "4000",
    "lr_schedule": "cosine",
    "white_balance": "true",
}
MODELS = {
    "both": CHOSEN,
    "images": {**CHOSEN, "inputs": "images"},
    "joints": {**CHOSEN, "inputs": "joints"},
    "transformer": {**CHOSEN, "architecture": "transformer"},
    # ablations of the research's model on both inputs, each without one of the choices
    "unpaired": {**CHOSEN, "pair_regions": "false"},  # the research's two sets of regions
    "no_paraphrases": {**CHOSEN, "paraphrases": "0"},
    "no_hue": {**CHOSEN, "hue": "false"},
    # chosen on the --tune-lighting collection: the regions' colours white-balanced against the table
    "no_white_balance": {**CHOSEN, "white_balance": "false"},
    # a candidate: the class the region attention rests on also says its word (chosen, or not, on
    # the validation split; Table 5.2's novel pairs are where it should show)
    "class_words": {**CHOSEN, "class_words": "true"},
}
RESEARCH_51 = {"both": 93.2, "images": 83.4, "joints": 47.1}  # Table 5.1's "All"
CONDITIONS = {  # Table 5.2: option, research's "All", goal
    "lighting": ("Light change (lighting=random)", 86.17, 90.0),
    "rotated": ("Motion change (rotate=45)", 52.67, 75.0),
    "novel": ("Novel objects (objects=novel)", 67.33, None),
    "pairs": ("Novel object-action pairs (pairs=held_out)", 81.0, 90.0),
}
# tuning collections (other seeds than Table 5.2's) where a candidate for a condition is chosen
TUNING = {"lighting": "lighting=random", "pairs": "pairs=held_out"}
# beside `both` in Table 5.2, as they fall: the light change's ablation, the novel pairs' candidate
GENERALIZING = ("no_white_balance", "class_words")
# a description says what the expert was asked to do: only the episodes where it did are labelled right
SUCCESSFUL = {"expert_success": "true"}
LENGTH_PENALTIES = (0.0, 1.0)  # the validation table's candidates (2.0 did no better than 1.0)
CASE_SEED = 7_000_000
BLUE_LIGHT = (0.25, 0.35, 1.0)
FAILED_OFFSET = 0.12  # rad on the acting arm's shoulder pan: the fingers come down beside the mug


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", type=Path, help="a describe collection (mmhub collect describe)")
    parser.add_argument("--detector", type=Path, help="a detector trained on describe frames")
    for name, (label, _, _) in CONDITIONS.items():
        parser.add_argument(f"--{name}", type=Path, help=f"a collection for Table 5.2: {label}")
    parser.add_argument(
        "--models", nargs="+", help=f"rows to train and report (default: all of {list(MODELS)})"
    )
    for name, option in TUNING.items():
        parser.add_argument(
            f"--tune-{name}",
            type=Path,
            help=f"a {option} collection from tuning seeds (not Table 5.2's): every model on it, "
            "where a choice for that condition is made",
        )
    parser.add_argument("--out", type=Path, default=Path("outputs/captioner"))
    parser.add_argument("--samples", type=int, default=500, help="Monte Carlo passes (Fig. 5.8)")
    parser.add_argument("--failed-picks", type=int, default=10, help="scenes for good vs failed picks")
    parser.add_argument(
        "--candidates",
        nargs="*",
        default=[],
        metavar="NAME=RUN",
        help="more trained runs for the validation table (e.g. another attention_dropout)",
    )
    parser.add_argument("--smoke", action="store_true", help="a tiny collection and budgets (minutes)")
    args = parser.parse_args()
    overrides: dict[str, str] = {}
    if args.smoke:
        args.out = (
            args.out if args.out != Path("outputs/captioner") else Path(tempfile.mkdtemp()) / "captioner"
        )
        args.dataset = args.out / "describe"
        if not args.dataset.exists():
            collect("describe", 10, args.dataset, workers=2, progress=False)
        args.lighting = args.tune_lighting = args.tune_pairs = args.dataset
        args.samples, args.failed_picks = 8, 1
        overrides = {"steps": "4", "eval_every": "2"}
    if args.dataset is None:
        parser.error("--dataset is required (or --smoke)")
    models = dict(MODELS)
    if args.detector:
        models["both_detector"] = {"detector_run": str(args.detector)}
    chosen = args.models or list(models)
    unknown = sorted(set(chosen) - set(models))
    if unknown:
        parser.error(f"--models: unknown rows {unknown}; choose from {list(models)}")
    args.out.mkdir(parents=True, exist_ok=True)
    runs = {
        name: train_until_finished(
            "captioner",
            args.dataset,
            args.out / "runs" / name,
            {**models[name], **overrides},
            where=SUCCESSFUL,
        )
        for name in chosen
    }
    report = Report(title="Captioner (research chapter 5: Tables 5.1-5.2, Figs. 5.8-5.9)")
    report.notes.append(
        f"Dataset {args.dataset} ({FrameTable(args.dataset, keys=[]).num_episodes} episodes). Every model "
        "is trained on the episodes whose expert succeeded (a description says what was asked), keeps the "
        "step with the lowest validation loss and is reported on its run's held-out test split (run.json), "
        "which no training or selection saw; Table 5.2 on every successful episode of collections recorded "
        "from other seeds."
    )
    candidates = {name: Path(run) for name, _, run in (c.partition("=") for c in args.candidates)}
    report.metrics["validation"] = validation_table(report, {**runs, **candidates})
    for name, option in TUNING.items():
        if tuning := getattr(args, f"tune_{name}"):
            report.metrics[f"tuning_{name}"] = tuning_table(report, {**runs, **candidates}, tuning, option)
    report.metrics["table_5_1"] = table_5_1(report, runs)
    if "both" in runs:
        generalizing = {name: runs[name] for name in ("both", *GENERALIZING) if name in runs}
        report.metrics["table_5_2"] = table_5_2(report, generalizing, args)
        report.metrics["uncertainty"] = uncertainty(report, runs["both"], args)
    report.metrics["training_seconds"] = {name: run_seconds(run) for name, run in runs.items()}
    report.metrics["args"] = {k: str(v) for k, v in vars(args).items()}
    print(write_report(report, args.out))


def held_out_samples(run: Path, dataset: Path | None = None, split: str = "test"):
    """A run's policy and its samples of one of its splits, or of every successful episode of
    `dataset`."""
    policy = load_policy(run)
    info = read_run_info(run)
    table = FrameTable(dataset or info["dataset"], keys=list(policy.config.windows()))
    episodes = select_episodes(table.root, SUCCESSFUL) if dataset else info["splits"][split]
    return policy, evaluation_samples(policy, table, episodes)


def held_out_metrics(run: Path, dataset: Path | None = None, coco: bool = True) -> dict[str, float]:
    policy, samples = held_out_samples(run, dataset)
    return caption_metrics(policy, samples, coco=coco)["summary"]


def percent(value: float | None) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{100 * value:.1f}"


def validation_table(report: Report, runs: dict[str, Path]) -> dict:
    """Every run on its validation split under each length penalty of the beam search: where the
    defaults (the penalty, and the choices the ablation rows leave out) are chosen; the test split
    stays unseen."""
    metrics, rows = {}, []
    for name, run in runs.items():
        policy, samples = held_out_samples(run, split="val")  # the regions, once per run
        for penalty in LENGTH_PENALTIES:
            policy.config.length_penalty = penalty
            # the module's function: the policy's method keeps one result per sample set, whatever
            # the penalty
            m = metrics[f"{name}/length_penalty={penalty}"] = caption_metrics(policy, samples, coco=False)[
                "summary"
            ]
            rows.append(
                [name, penalty, *(percent(m.get(f"features/{c}")) for c in (*FEATURE_COLUMNS, "parsed"))]
            )
    report.tables.append(
        Table(
            "Validation split: every model under each length penalty of the beam (%)",
            ["model", "length penalty", *FEATURE_COLUMNS, "parsed"],
            rows,
        )
    )
    return metrics


def tuning_table(report: Report, runs: dict[str, Path], dataset: Path, option: str) -> dict:
    """Every run on every successful episode of a tuning collection of a Table 5.2 condition."""
    metrics = {name: held_out_metrics(run, dataset, coco=False) for name, run in runs.items()}
    report.tables.append(
        Table(
            f"Tuning collection, {option} ({dataset}; not Table 5.2's seeds): every model (%)",
            ["model", *FEATURE_COLUMNS, "episodes"],
            [
                [name, *(percent(m.get(f"features/{c}")) for c in FEATURE_COLUMNS), int(m["episodes"])]
                for name, m in metrics.items()
            ],
        )
    )
    return metrics


def table_5_1(report: Report, runs: dict[str, Path]) -> dict:
    metrics = {name: held_out_metrics(run) for name, run in runs.items()}
    rows = []
    for name, m in metrics.items():
        research = RESEARCH_51.get(name)
        features = [percent(m.get(f"features/{c}")) for c in (*FEATURE_COLUMNS, "parsed")]
        rows.append([name, *features, f"{research:.1f}" if research else "-", int(m["episodes"])])
    report.tables.append(
        Table(
            "Table 5.1: described features read back by the parser, held-out test episodes (%)",
            ["model", *FEATURE_COLUMNS, "parsed", "research All", "episodes"],
            rows,
        )
    )
    report.tables.append(
        Table(
            "Caption metrics against the recorded description (pycocoevalcap), held-out test episodes",
            ["model", *COCO_COLUMNS],
            [
                [name, *(f"{m.get(f'coco/{c}', float('nan')):.3f}" for c in COCO_COLUMNS)]
                for name, m in metrics.items()
            ],
        )
    )
    tasks = sorted({k.split("/")[1] for m in metrics.values() for k in m if k.startswith("all/")})
    report.tables.append(
        Table(
            "All features right, per task (%)",
            ["model", *tasks],
            [[name, *(percent(m.get(f"all/{t}")) for t in tasks)] for name, m in metrics.items()],
        )
    )
    return metrics


def table_5_2(report: Report, runs: dict[str, Path], args) -> dict:
    """`both` and each candidate on every successful episode of each collection given: per model,
    per condition."""
    metrics, rows = {name: {} for name in runs}, []
    for condition, (label, research, goal) in CONDITIONS.items():
        dataset = getattr(args, condition)
        if dataset is None:
            continue
        for name, run in runs.items():
            m = metrics[name][condition] = held_out_metrics(run, dataset, coco=False)
            rows.append(
                [label, name, *(percent(m.get(f"features/{c}")) for c in FEATURE_COLUMNS),
                 f"{research:.1f}", f">= {goal:.0f}" if goal else "-", int(m["episodes"])]
            )  # fmt: skip
    if rows:
        report.tables.append(
            Table(
                "Table 5.2: generalization of the both-inputs model (and of no_white_balance and "
                "class_words where trained), successful episodes per collection (%)",
                ["condition", "model", *FEATURE_COLUMNS, "research All", "goal All", "episodes"],
                rows,
            )
        )
    return metrics


# --- uncertainty: Figs. 5.8 and 5.9 ------------------------------------------------------------------
@dataclass
class Case:
    name: str
    seed: int
    objects: str = "known"
    rotate: float = 0.0
    light: tuple[float, float, float] | None = None
    failed: bool = False


def simulated_episode(case: Case) -> tuple[dict, dict]:
    """The left arm's pick of the mug in `case`: the captioner's observation (whole joint trace,
    first and last frames and their boxes) and what the suite measured."""
    from mmhub.envs.describe.env import cached_env

    # one env per geometry and process; its reset restores the default light after a blue one
    env = cached_env(case.objects, task="pick", agent="left", object="mug", rotate=case.rotate)
    obs = env.reset(case.seed)
    if case.light is not None:
        env.world.mj_model.light_diffuse[:] = case.light
        obs["observation.images.overview"] = env.world.render("overview")
    frames = [obs]
    for joints, grips in env.expert_plan():
        if case.failed:
            joints = joints.copy()
            joints[0] += FAILED_OFFSET
        frames.append(env.step(np.concatenate([joints, grips])).observation)
    outcome = env.outcome()
    colour = next(p.colour for p in env.plan.placements if p.kind == "mug")
    observation = {
        JOINTS: np.stack([f[JOINTS] for f in frames]),
        IMAGE: np.stack([frames[0][IMAGE], frames[-1][IMAGE]]),
        OBJECTS: np.stack([frames[0][OBJECTS], frames[-1][OBJECTS]]),
    }
    return observation, {
        "success": outcome.success,
        **outcome.measures,
        "colour": colour,
        "text": frames[0]["task"],
    }


def arm_bases() -> dict[str, np.ndarray]:
    from mmhub.envs.describe.env import cached_env

    world = cached_env("known").world
    return {arm: world.base_xy(arm) for arm in ("left", "right")}


def mug_seed(colour: str | None = None, start: int = CASE_SEED) -> int:
    """The first seed from `start` whose left-arm mug pick has a mug of `colour` (any colour: None)."""
    from mmhub.envs.describe.scene import sample_scene

    for seed in range(start, start + 10_000):
        plan = sample_scene(np.random.default_rng(seed), "pick", "left", arm_bases(), acted="mug")
        found = next(p.colour for p in plan.placements if p.kind == "mug")
        if colour is None or found == colour:
            return seed
    raise RuntimeError(f"no seed from {start} has a {colour} mug")


def word_spread(prediction) -> dict[str, float]:
    """The mean spread (std over the passes) of the chosen words stating each feature."""
    words = prediction.extras["words"][:-1]
    spans = feature_words(" ".join(words))
    std = prediction.extras["word_std"]
    spread = {slot: float(std[positions].mean()) for slot, positions in spans.items() if positions}
    spread["sentence"] = float(std.mean())
    return spread


def uncertainty(report: Report, run: Path, args) -> dict:
    policy = load_policy(run)
    base = mug_seed("red")
    other = mug_seed("blue")
    cases = [
        Case("base: a red mug picked up", base),
        Case("changed motion: the mug turned (rotate=45)", base, rotate=45.0),
        Case("blue light", base, light=BLUE_LIGHT),
        Case("changed colour: a blue mug", other),
        Case("failed pick: the fingers knock the mug", base, failed=True),
        Case("changed object: the novel mug", base, objects="novel"),
    ]
    results = {}
    figure, axes = plt.subplots(len(cases), 1, figsize=(12, 2.6 * len(cases)))
    for case, axis in zip(cases, axes, strict=True):
        observation, measured = simulated_episode(case)
        prediction = policy.predict(observation, samples=args.samples)
        results[case.name] = {
            "sentence": prediction.extras["sentence"],
            "recorded": measured.pop("text"),
            "measured": measured,
            "spread": word_spread(prediction),
        }
        word_distribution_plot(axis, prediction, policy.vocabulary.words, case.name)
    figure.tight_layout()
    report.add_figure(
        args.out,
        "word_distributions.png",
        f"Fig. 5.8: {args.samples} Monte Carlo passes per case: the chosen word's mean probability (bar, "
        "with its std) and the runner-up's (grey), per generated position",
        figure,
    )
    report.tables.append(
        Table(
            "Fig. 5.8's cases: what the captioner said, and what the simulator measured",
            ["case", "generated", "parses", "pick succeeded", "mean word std"],
            [
                [
                    n,
                    r["sentence"],
                    parse(r["sentence"]) is not None,
                    r["measured"]["success"],
                    f"{r['spread']['sentence']:.3f}",
                ]
                for n, r in results.items()
            ],
        )  # fmt: skip
    )
    spread_figure(report, args.out, results)
    results["good_vs_failed"] = good_vs_failed(report, policy, args)
    return results


def word_distribution_plot(axis, prediction, words: list[str], title: str) -> None:
    mean, std = prediction.mean, prediction.std
    chosen = mean.argmax(-1)
    second = mean.clone()
    second[torch.arange(len(chosen)), chosen] = -1
    runner = second.argmax(-1)
    x = np.arange(len(chosen))
    rows = torch.arange(len(chosen))
    axis.bar(x - 0.2, mean[rows, chosen], 0.4, yerr=std[rows, chosen], color="tab:blue", capsize=2)
    axis.bar(x + 0.2, mean[rows, runner], 0.4, yerr=std[rows, runner], color="0.6", capsize=2)
    axis.set_xticks(x, [f"{words[c]}\n{words[r]}" for c, r in zip(chosen, runner, strict=True)], fontsize=7)
    axis.set_ylim(0, 1.05)
    axis.set_title(title, fontsize=9)


def spread_figure(report: Report, out: Path, results: dict) -> None:
    slots = ["action", "agent", "direction", "object", "colour"]
    figure, axis = plt.subplots(figsize=(10, 3.5))
    width = 0.8 / len(results)
    for i, (name, r) in enumerate(results.items()):
        values = [r["spread"].get(s, np.nan) for s in slots]
        axis.bar(np.arange(len(slots)) + i * width, values, width, label=name.split(":")[0])
    axis.set_xticks(np.arange(len(slots)) + 0.4 - width / 2, slots)
    axis.set_ylabel("std of the word's probability")
    axis.legend(fontsize=7)
    report.add_figure(
        out, "feature_spread.png", "Fig. 5.9: spread of the words stating each feature, per case", figure
    )


def good_vs_failed(report: Report, policy, args) -> dict:
    """The same scenes picked well and with the fingers knocking the mug: spread of each sentence."""
    good, failed, seed = [], [], CASE_SEED + 500
    for _ in range(args.failed_picks):
        seed = mug_seed(start=seed + 1)
        for bucket, fail in ((good, False), (failed, True)):
            observation, measured = simulated_episode(Case("", seed, failed=fail))
            if measured["success"] == (not fail):  # a "failed" pick that still lifts the mug is not one
                bucket.append(word_spread(policy.predict(observation, samples=args.samples)))
    rows = []
    for slot in ("sentence", "direction", "object", "colour"):
        g = [s[slot] for s in good if slot in s]
        f = [s[slot] for s in failed if slot in s]
        rows.append([slot, f"{np.mean(g):.3f} ± {np.std(g):.3f}" if g else "-",
                     f"{np.mean(f):.3f} ± {np.std(f):.3f}" if f else "-"])  # fmt: skip
    report.tables.append(
        Table(
            f"Spread of the generated words, good against failed picks ({len(good)} good, {len(failed)} "
            f"failed, of {args.failed_picks} scenes from seed {CASE_SEED + 501})",
            ["words", "good picks", "failed picks"],
            rows,
        )
    )
    return {"good": good, "failed": failed}


if __name__ == "__main__":
    main()
