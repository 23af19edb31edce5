"""The reward model's results: Mountain Car (the research's Table 6.1, Figs. 6.3 and 6.4) and
tabletop task separation (Fig. 6.5).

Trains the models it needs on `--dataset` (`mmhub train reward`: the full model, the research's
loss alone (eq. 6.3), the MSE and no-routing ablations, and the research's language input,
trainable token embeddings), collects new
trajectories for the motion-generalization row (seeds from 5,000,000, which no collection uses),
then writes metrics.json, report.md and report.html with:
- Table 6.1: the reward of a "top" description against top / middle / bottom trajectories of the
  run's held-out test split (mean ± std), per model, plus verbal generalization (the held-out
  descriptions of dataset_cards/mountaincar_novel_descriptions.txt, in words the templates never
  use) and motion generalization (new trajectories, the training split's descriptions);
- the violins of matching vs non-matching descriptions per behaviour (Fig. 6.3);
- Sarsa(lambda) with tile coding trained on the learned reward for "reach the top" and on the
  environment's own reward, same seeds and budget: learning curves (Fig. 6.4) and success over 100
  greedy test episodes (reset seeds from 9,500,000); the learned reward's calibration is chosen on
  tuning seeds first.
- success detection: behaviour cloning asked for each behaviour, each rollout scored against its
  instruction; the AUROC of that reward as a detector of the suite's success predicate, for the
  full model and eq. 6.3 alone, on tuning seeds (which chose the default loss) and reporting seeds.
With `--tabletop`, it trains the tabletop candidates and the no-image ablation under
--out/tabletop/runs and writes Fig. 6.5: per aspect (quantity, shape, picking, action) the reward
of each held-out episode's own description against a counterfactual one, the AUROC and the share
of episodes whose own description wins; the candidate is chosen on the validation split.
The learned reward is calibrated on the validation split only (see `LearnedReward`). Resumable:
trained runs under --out/runs are reused (an interrupted one resumes), so rerun to continue.

    .venv/bin/mmhub collect mountaincar --episodes 200 --root outputs/reward/mc200
    .venv/bin/python scripts/eval_reward.py --dataset outputs/reward/mc200 --out outputs/reward --workers 2 \
        --tabletop outputs/tabletop/demos
    .venv/bin/python scripts/eval_reward.py --smoke      # the same path on a tiny collection, minutes
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from mmhub.envs.mountaincar.suite import BEHAVIOURS
from mmhub.envs.tabletop.counterfactuals import ASPECTS
from mmhub.envs.tabletop.objects import NUM_CLASSES
from mmhub.policies.reward.analysis import (
    aspect_groups,
    aspect_metrics,
    aspect_table,
    behaviour_groups,
    separation_metrics,
    violin_figure,
)
from mmhub.policies.reward.configuration_reward import TABLETOP as REWARD_TABLETOP
from mmhub.policies.reward.sarsa import SarsaLambda, StepReward, success_rate, train_agent

from mmhub.collect import collect
from mmhub.datasets.loading import FrameTable, WindowedDataset
from mmhub.evaluation import EVAL_SEED, TUNING_SEED, auroc, rollout
from mmhub.parallel import progress_map, single_thread_torch
from mmhub.policy import load_policy
from mmhub.reports import Report, Table, plt, write_report
from mmhub.runs import read_metrics, read_run_info, run_seconds
from mmhub.training import run_finished, train, train_until_finished

NO_ROUTING = "[[0, 1, 1], [1, 0, 1], [1, 1, 0]]"  # every channel attends to every other
MODELS = {
    "full": {},  # the defaults: the symmetric loss (chosen on validation and tuning seeds: see its config)
    "eq_6_3": {"loss": "contrastive"},  # the research's loss alone
    "mse": {"loss": "mse"},
    "no_routing": {"routing": NO_ROUTING},
    "learned_language": {"language_encoder": "learned"},
}
TOP = BEHAVIOURS.index("top")
# tabletop: the suite's layout (joints, velocities, gripper, image) with the image kept as a grid
# or max-pooled, with or without its motion planes, eq. 6.3 or the symmetric loss, pairs of any two
# behaviours or half of them one field apart (the candidates, chosen on validation), and the
# suite's defaults without the image. Each candidate names every setting the choice is between, so
# that a change of the defaults does not change what it trains.
NO_IMAGE = json.dumps(json.loads(REWARD_TABLETOP["channels"])[:-1])
OBJECT_TOKENS = {
    "channels": json.dumps([*json.loads(NO_IMAGE), "objects=c:annotation.objects"]),
    "object_classes": str(NUM_CLASSES),
    "object_tokens": "true",
}

OBJECTS_ALONE = {
    **OBJECT_TOKENS,
    "channels": json.dumps(["objects=c:annotation.objects"]),
    "scene_negatives": "1.0",
    "steps": "2000",
}


def tabletop_candidate(pooling: str, motion: bool, loss: str, near: float) -> dict[str, str]:
    return {
        "image_pooling": pooling,
        "image_motion": json.dumps(motion),
        "loss": loss,
        "near_fraction": str(near),
    }


TABLETOP_MODELS = {
    "any_pairs": tabletop_candidate("grid", False, "contrastive", 0.0),
    "near_pairs": tabletop_candidate("grid", False, "contrastive", 0.5),
    "max_pooled_image": tabletop_candidate("max", False, "contrastive", 0.0),
    "motion_image": tabletop_candidate("max", True, "contrastive", 0.0),
    "motion_symmetric": tabletop_candidate("max", True, "symmetric", 0.0),
    "motion_near_symmetric": tabletop_candidate("max", True, "symmetric", 0.5),
    "no_image": {"channels": NO_IMAGE},
    # the objects' recorded boxes (the simulator's ground truth), one token per object class, in
    # place of the image; then also ranking below each episode's own sentence an instruction its
    # scene could have had instead (another cup or bowl, the other amount), trained longer
    "object_tokens": OBJECT_TOKENS,
    "object_tokens_negatives": {**OBJECT_TOKENS, "scene_negatives": "1.0", "steps": "2400"},
    # ... the objects channel alone, on every episode and on the pick episodes alone: does the
    # picked cup separate when nothing else is to be learnt?
    "objects_alone": OBJECTS_ALONE,
    "picks_object_tokens": OBJECTS_ALONE,
}
TABLETOP_WHERE = {"picks_object_tokens": {"subtask": "pick"}}  # rows trained on some episodes only
# the suite's default is chosen among the rows trained on every episode
CANDIDATES = tuple(name for name in TABLETOP_MODELS if name != "no_image" and name not in TABLETOP_WHERE)
nan = float("nan")
# (row, model, trajectories, descriptions, research's top / middle / bottom)
ROWS = [
    ("1 Full model", "full", "test", "dataset", (9.40, -5.92, -10.91)),
    ("1b The research's loss alone (eq. 6.3)", "eq_6_3", "test", "dataset", (9.40, -5.92, -10.91)),
    ("2 MSE instead of the contrastive loss", "mse", "test", "dataset", (-13.12, -12.68, -12.34)),
    ("3 No routing", "no_routing", "test", "dataset", (9.12, 3.41, 9.61)),
    ("4 Verbal generalization", "full", "test", "novel", (8.16, 7.88, 8.26)),
    ("4b Verbal generalization, trainable token embeddings", "learned_language", "test", "novel", None),
    ("5 Motion generalization", "full", "new", "training", (8.36, -5.09, -10.32)),
]
INSTRUCTION = "the car drives up to the top of the mountain"  # what the RL agent is asked for
MOTION_SEED = 5_000_000
# Sarsa(lambda) seeds: the reward's design (see LearnedReward) is chosen on tuning seeds (training
# resets from 0, test resets from 9,000,000); the reported runs use seeds no choice saw
TUNE_RL_SEED, TUNE_TEST_SEED = 0, 9_000_000
RL_SEED, TEST_SEED = 100_000, 9_500_000
CALIBRATIONS = ("episodes", "prefixes")
# the agent's settings, part of every Sarsa job (and so of its cache key): a rerun after a change
# to them trains again instead of reporting the cached runs of the old settings
AGENT = json.dumps(
    {f.name: f.default for f in dataclasses.fields(SarsaLambda) if f.init and f.name != "seed"}
)
NOVEL = Path(__file__).resolve().parents[1] / "dataset_cards" / "mountaincar_novel_descriptions.txt"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", type=Path, help="a mountaincar collection (200 episodes)")
    parser.add_argument("--tabletop", type=Path, help="a tabletop collection (pick and pour episodes)")
    parser.add_argument("--out", type=Path, default=Path("outputs/reward"))
    parser.add_argument(
        "--tabletop-models",
        nargs="+",
        choices=list(TABLETOP_MODELS),
        default=list(TABLETOP_MODELS),
        help="the tabletop rows to train and report (default: all)",
    )
    parser.add_argument("--new-trajectories", type=int, default=60, help="for the motion row")
    parser.add_argument("--rl-seeds", type=int, default=5, help="Sarsa(lambda) runs per reward")
    parser.add_argument("--rl-episodes", type=int, default=200, help="training episodes per run")
    parser.add_argument("--test-episodes", type=int, default=100)
    parser.add_argument("--detection-episodes", type=int, default=30, help="BC rollouts per behaviour")
    parser.add_argument("--workers", type=int, default=1, help="processes for the Sarsa(lambda) runs")
    parser.add_argument("--smoke", action="store_true", help="tiny collection and budgets (minutes)")
    args = parser.parse_args()
    steps = None
    if args.smoke:
        args.out = args.out if args.out != Path("outputs/reward") else Path(tempfile.mkdtemp()) / "reward"
        args.dataset = args.out / "mc"
        if not args.dataset.exists():
            collect("mountaincar", 12, args.dataset, workers=1, progress=False)
        args.new_trajectories, args.rl_seeds, args.rl_episodes, args.test_episodes = 6, 1, 2, 2
        args.detection_episodes = 1
        steps = "4"
    if args.dataset is None and args.tabletop is None:
        parser.error("--dataset or --tabletop is required (or --smoke)")
    args.out.mkdir(parents=True, exist_ok=True)
    report = Report(title="Language-conditioned reward model (research chapter 6: Table 6.1, Figs. 6.3-6.5)")
    if args.dataset is not None:
        mountaincar(report, args, steps)
    if args.tabletop is not None:
        report.metrics["tabletop"] = tabletop(report, args, steps)
    report.metrics["args"] = {k: str(v) for k, v in vars(args).items()}
    print(write_report(report, args.out))


def mountaincar(report: Report, args, steps: str | None) -> None:
    """Table 6.1, Fig. 6.3, Fig. 6.4 and success detection on the mountaincar collection."""
    runs = {}
    for name, overrides in MODELS.items():
        if steps:
            overrides = {**overrides, "steps": steps, "eval_every": steps}
        runs[name] = train_until_finished("reward", args.dataset, args.out / "runs" / name, overrides)
    new = args.out / "new_trajectories"
    if not new.exists():
        collect("mountaincar", args.new_trajectories, new, seed=MOTION_SEED, workers=1, progress=False)

    report.notes.append(
        f"Mountain Car: dataset {args.dataset} ({FrameTable(args.dataset, keys=[]).num_episodes} "
        "episodes); every model is selected on its validation split and reported on its held-out "
        f"test split (the run's run.json), or on {args.new_trajectories} new trajectories (reset seeds "
        f"from {MOTION_SEED}). "
        "Rewards are on the scale each model learned (a contrastive loss fixes differences, not levels), "
        "so compare rows by separation, not by value."
    )
    rows, metrics = [], {}
    for row, model, trajectories, descriptions, research in ROWS:
        policy = load_policy(runs[model])
        samples = split_samples(policy, runs[model], trajectories, new)
        scores = policy.behaviour_scores(
            samples,
            descriptions=row_descriptions(policy, runs[model], descriptions),
            own=descriptions == "dataset",
        )
        result = separation_metrics(scores, list(BEHAVIOURS))
        metrics[row] = result
        cells = [
            f"{result.get(f'described_top_vs_{b}_mean', nan):.2f} ± "
            f"{result.get(f'described_top_vs_{b}_std', nan):.2f}"
            for b in ("top", "middle", "bottom")
        ]
        rows.append(
            [
                row,
                *cells,
                f"{result.get('top_separation_std', nan):.1f}",
                f"{result['auroc']:.3f}",
                " / ".join(f"{v:.2f}" for v in research) if research else "-",
            ]
        )
        if row.startswith("1 "):
            violin_figure(
                report,
                args.out,
                behaviour_groups(scores, list(BEHAVIOURS)),
                "separation_full.png",
                "Fig. 6.3: full model, held-out episodes: matching (green) vs other descriptions (orange)",
            )
        if row.startswith("4 "):
            violin_figure(
                report,
                args.out,
                behaviour_groups(scores, list(BEHAVIOURS)),
                "separation_verbal.png",
                "Verbal generalization: held-out novel descriptions, matching (green) vs other (orange)",
            )
    report.tables.append(
        Table(
            "Table 6.1: reward of a 'top' description against each behaviour",
            [
                "experiment",
                "top",
                "middle",
                "bottom",
                "separation (std)",
                "AUROC (all descriptions)",
                "research top / middle / bottom",
            ],
            rows,
        )
    )
    report.tables.append(training_table(runs))
    report.tables.append(tuning_table(runs, metrics))

    detection = success_detection({name: runs[name] for name in ("full", "eq_6_3")}, args, steps)
    metrics["success_detection"] = detection["summary"]
    report.tables.append(detection["table"])

    rl = reinforcement(runs["full"], args)
    metrics["sarsa"] = rl["summary"]
    report.tables.append(rl["table"])
    curves_figure(report, args.out, rl["curves"], args)
    report.metrics.update(
        {
            "table_6_1": metrics,
            "training": {n: training_summary(r) for n, r in runs.items()},
            "sarsa": rl["summary"],
            "success_detection": detection["summary"],
        }
    )
    print(
        json.dumps(
            {
                row: {k: round(metrics[row][k], 3) for k in ("top_separation_std", "auroc")}
                for row, *_ in ROWS
            },
            indent=1,
        )
    )
    print(json.dumps(rl["summary"], indent=1))


# --- tabletop task separation (Fig. 6.5) -----------------------------------------------------------
def tabletop(report: Report, args, steps: str | None) -> dict:
    """Per model, how well the reward tells an episode's own description from one that differs in
    quantity, bowl shape, picked cup or action: the pair-sampling variant chosen on the validation
    split, every model reported on the held-out test split; Fig. 6.5 for the chosen one."""
    runs = {}
    for name in args.tabletop_models:
        overrides = TABLETOP_MODELS[name]
        if steps:
            overrides = {**overrides, "steps": steps, "eval_every": steps}
        runs[name] = train_until_finished(
            "reward",
            args.tabletop,
            args.out / "tabletop" / "runs" / name,
            overrides,
            where=TABLETOP_WHERE.get(name),
        )
    scores = {}
    for name, run in runs.items():
        policy = load_policy(run)
        for split in ("val", "test"):
            scores[name, split] = policy.aspect_scores(split_samples(policy, run, split, None))
    metrics = {f"{name} {split}": aspect_metrics(s) for (name, split), s in scores.items()}
    # the sampling choice, on validation episodes: the mean of the four aspects' AUROCs
    candidates = [name for name in runs if name in CANDIDATES]
    chosen = max(candidates, key=lambda name: mean_aspect_auroc(metrics[f"{name} val"]))
    rows = []
    for name, split in scores:
        result = metrics[f"{name} {split}"]
        if split == "test" or name in CANDIDATES:
            cells = [
                f"{result[f'{a}_auroc']:.3f} / {result[f'{a}_pair_accuracy']:.0%}"
                if f"{a}_auroc" in result
                else "-"
                for a in ASPECTS
            ]
            rows.append(
                [
                    name + (" (chosen)" if name == chosen else ""),
                    split,
                    *cells,
                    f"{mean_aspect_auroc(result):.3f}",
                ]
            )
    table = FrameTable(args.tabletop, keys=[])
    report.notes.append(
        f"Tabletop: dataset {args.tabletop} ({table.num_episodes} episodes); per held-out episode its "
        "description and a counterfactual one that differs in one aspect, drawn from the same template "
        "with one word swapped (quantity, bowl shape, which cup) or a pick against a pour of the same "
        "scene (action); envs/tabletop/counterfactuals.py. The image's pooling and motion planes, the loss, "
        "the pair sampling and the objects' recorded boxes in place of the image (object_tokens: the "
        "simulator's ground truth, recorded in every tabletop episode) are compared on the validation split "
        f"(best among the rows run: {chosen}); every reported number is on the test split."
    )
    report.tables.append(
        Table(
            "Fig. 6.5 as a table: AUROC of matching vs counterfactual descriptions / share of episodes whose "
            "own description scores higher",
            ["model", "split", *ASPECTS, "mean AUROC"],
            rows,
        )
    )
    report.tables.append(aspect_table(scores[chosen, "test"], f"{chosen}, held-out test episodes"))
    violin_figure(
        report,
        args.out,
        aspect_groups(scores[chosen, "test"]),
        "tabletop_separation.png",
        f"Fig. 6.5: {chosen}, held-out episodes: own description (green) vs one that differs in one "
        "aspect (orange)",
        xlabel="the descriptions differ in",
    )
    report.tables.append(training_table(runs, "Tabletop training (validation split)"))
    print(json.dumps({k: round(mean_aspect_auroc(v), 3) for k, v in metrics.items()}, indent=1))
    return {
        "chosen": chosen,
        "separation": metrics,
        "training": {n: training_summary(r) for n, r in runs.items()},
    }


def mean_aspect_auroc(result: dict[str, float]) -> float:
    return float(np.mean([result[f"{a}_auroc"] for a in ASPECTS if f"{a}_auroc" in result]))


# --- Table 6.1 -------------------------------------------------------------------------------------
def split_samples(policy, run: Path, which: str, new: Path):
    """A run's held-out test split, or every episode of the new collection, as PairSamples."""
    if which == "new":
        root, episodes = new, None
    else:
        info = read_run_info(run)
        root, episodes = Path(info["dataset"]), info["splits"][which]
    table = FrameTable(root, keys=list(policy.config.windows()))
    return policy.select_samples(WindowedDataset(table, policy.config.windows(), episodes), "test")


def row_descriptions(policy, run: Path, which: str) -> dict[int, list[str]] | None:
    """The descriptions a row scores with: the scored split's own (None), the novel held-out
    sentences, or those of the run's training split."""
    if which == "dataset":
        return None
    if which == "novel":
        return novel_descriptions("test")
    training = split_samples(policy, run, "train", None)
    return {c: [training.episodes[i].sentence for i in idx] for c, idx in training.by_class.items()}


def novel_descriptions(split: str) -> dict[int, list[str]]:
    """The novel sentences of one split (`tune` or `test`) by behaviour index."""
    out: dict[int, list[str]] = {}
    for line in NOVEL.read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        head, sentence = (part.strip() for part in line.split("|", 1))
        which, behaviour = head.split()
        if which == split:
            out.setdefault(BEHAVIOURS.index(behaviour), []).append(sentence)
    return out


def tuning_table(runs: dict[str, Path], metrics: dict) -> Table:
    """What chose the language encoder: separation of the top description on the validation split
    with the novel `tune` sentences (the reported rows use the test split and the `test` sentences)."""
    rows = []
    for model in ("full", "learned_language"):
        policy = load_policy(runs[model])
        samples = split_samples(policy, runs[model], "val", None)
        scores = policy.behaviour_scores(samples, descriptions=novel_descriptions("tune"), own=False)
        result = separation_metrics(scores, list(BEHAVIOURS))
        metrics[f"tuning: {model}"] = result
        encoder = policy.config.language_encoder
        rows.append(
            [model, encoder, f"{result.get('top_separation_std', nan):.1f}", f"{result['auroc']:.3f}"]
        )
    return Table(
        "Tuning: the language encoder, on validation episodes with the novel `tune` sentences",
        ["model", "language_encoder", "top separation (std)", "AUROC"],
        rows,
    )


def training_summary(run: Path) -> dict:
    records = read_metrics(run)
    val = [r for r in records if r.get("split") == "val"]
    best = min(val, key=lambda r: r["loss"]) if val else {}
    return {
        "steps": records[-1]["step"] if records else 0,
        "best_val_step": best.get("step"),
        "best_val_loss": best.get("loss"),
        "best_val_pair_accuracy": best.get("pair_accuracy"),
        "minutes": run_seconds(run) / 60,
    }


def training_table(runs: dict[str, Path], title: str = "Training (validation split)") -> Table:
    rows = []
    for name, run in runs.items():
        s = training_summary(run)
        rows.append(
            [
                name,
                s["steps"],
                s["best_val_step"],
                s["best_val_loss"],
                s["best_val_pair_accuracy"],
                f"{s['minutes']:.1f}",
            ]
        )
    return Table(
        title,
        ["model", "steps", "best step", "best val loss", "val pair accuracy", "minutes"],
        rows,
    )


# --- the reward model as a success detector ------------------------------------------------------
def success_detection(reward_runs: dict[str, Path], args, steps: str | None) -> dict:
    """Behaviour cloning trained on the dataset's top episodes, rolled out asked for each behaviour
    (`--option behaviour=...`; it drives the same way whatever it is asked), each rollout scored
    by each reward model against its instruction: the AUROC of that reward as a detector of the
    suite's success predicate (landing in the asked behaviour's class), on the tuning seeds (which
    chose the default loss) and on the reporting seeds."""
    overrides = {"steps": steps or "1500", "eval_every": steps or "250"}
    bc = args.out / "runs" / "bc_top"
    if not run_finished(bc):
        shutil.rmtree(bc, ignore_errors=True)
        train("bc", args.dataset, bc, overrides=overrides, where={"behaviour": "top"}, progress=False)
    scorers = {name: load_policy(run) for name, run in reward_runs.items()}
    summary, rows = {}, []
    for seeds, first in (("tuning", TUNING_SEED), ("reporting", EVAL_SEED)):
        results = []
        for behaviour in BEHAVIOURS:
            results += rollout(
                bc,
                "mountaincar",
                args.detection_episodes,
                seed=first,
                progress=False,
                record=("observation.state",),
                behaviour=behaviour,
            )
        success = np.array([r.success for r in results])
        asked = np.array([r.options["behaviour"] for r in results])
        for name, scorer in scorers.items():
            rewards = scorer.score([r.trajectory for r in results], [r.task for r in results])
            summary[f"{name} {seeds}"] = {
                "rollouts": len(results),
                "successes": int(success.sum()),
                "auroc": auroc(rewards, success),
                "per_behaviour_success": {b: float(success[asked == b].mean()) for b in BEHAVIOURS},
            }
            means = [
                " / ".join(_mean(rewards[won & (asked == b)]) for won in (success, ~success))
                for b in BEHAVIOURS
            ]
            rows.append(
                [name, f"{seeds} (from {first:,})", f"{int(success.sum())} / {len(results)}", *means]
                + [f"{summary[f'{name} {seeds}']['auroc']:.3f}"]
            )
    table = Table(
        f"Success detection: BC (trained on top episodes) asked for each behaviour, "
        f"{args.detection_episodes} rollouts each; each rollout's reward against its instruction as a "
        "detector of the suite's success (one threshold for every instruction)",
        [
            "reward model",
            "seeds",
            "successes",
            *(f"asked {b}: mean reward success / failure" for b in BEHAVIOURS),
            "AUROC",
        ],
        rows,
    )
    return {"summary": summary, "table": table}


# --- Sarsa(lambda) on the learned reward -----------------------------------------------------------
class LearnedReward(StepReward):
    """Every step, log p: p the probability that the trajectory so far matches `INSTRUCTION`, from
    the reward model's score through a logistic fit (Platt scaling) on validation episodes,
    `calibration` saying on what: whole episodes, top against the others, or every prefix the agent
    would be scored on, labelled by whether it has reached the top so far. Never positive, so
    reaching the goal, which ends the episode, is never worth avoiding: with a positive reward for
    top-like trajectories (the first design, the score rescaled to about +1 / -1) the agents learned
    to swing near the goal and collect it instead of ending the episode. Validation episodes (the
    training split's where the validation split lacks a behaviour): nothing reported is used."""

    def __init__(self, run: Path, calibration: str = "prefixes") -> None:
        from sklearn.linear_model import LogisticRegression

        self.policy = load_policy(run)
        samples = split_samples(self.policy, run, "val", None)
        if TOP not in samples.by_class or len(samples.by_class) < 2:  # tiny collections: the training split
            samples = split_samples(self.policy, run, "train", None)
        if calibration == "prefixes":
            score, so_far = self.policy.prefix_scores(samples, INSTRUCTION)
            matching = so_far == TOP
        else:
            scores = self.policy.behaviour_scores(
                samples, descriptions={c: [INSTRUCTION] for c in samples.by_class}, own=False
            )
            score = scores["rewards"][:, scores["classes"].index(TOP)]
            matching = scores["behaviour"] == TOP
        fit = LogisticRegression().fit(score[:, None], matching)
        self.slope, self.intercept = float(fit.coef_[0, 0]), float(fit.intercept_[0])

    def reset(self, state: np.ndarray) -> None:
        self.states, self.actions, self.reward = [], [], 0.0

    def step(self, state: np.ndarray, action: int, next_state: np.ndarray) -> float:
        """Rescored once per trajectory token (`stride` steps, the model's resolution), and on the
        first step; in between the last score holds."""
        self.states.append(np.asarray(state, dtype=np.float32))
        self.actions.append(np.eye(3, dtype=np.float32)[action])
        if len(self.states) % self.policy.config.stride == 1 or self.policy.config.stride == 1:
            trajectory = {"observation.state": np.stack(self.states), "action": np.stack(self.actions)}
            score = float(self.policy.score([trajectory], [INSTRUCTION])[0])
            self.reward = -float(np.logaddexp(0.0, -(self.slope * score + self.intercept)))  # log sigmoid
        return self.reward


def _sarsa_job(job) -> dict:
    kind, calibration, run, seed, test_seed, episodes, test_episodes, settings = job
    torch.set_num_threads(1)
    reward = LearnedReward(Path(run), calibration) if kind == "learned" else None
    make_env = lambda: gym.make("MountainCar-v0")  # noqa: E731
    started = time.time()
    agent, curve = train_agent(make_env, reward, episodes, seed=seed, **json.loads(settings))
    return {
        "kind": kind,
        "seed": seed,
        "curve": curve,
        "seconds": time.time() - started,
        "test_success": success_rate(agent, make_env, test_episodes, test_seed + seed),
    }


def episodes_to_solve(curve: list[dict], streak: int = 10) -> int | None:
    """The training episode that ends the first run of `streak` episodes all reaching the goal."""
    run = 0
    for i, record in enumerate(curve):
        run = run + 1 if record["reached"] else 0
        if run == streak:
            return i + 1
    return None


def run_sarsa_jobs(jobs: list[tuple], args) -> list[dict]:
    """The results of `jobs` (see `_sarsa_job`), cached in --out: a rerun only adds what is missing."""
    cache = args.out / "sarsa_runs.json"
    done = {tuple(r["job"]): r for r in json.loads(cache.read_text())} if cache.exists() else {}
    todo = [job for job in jobs if tuple(job) not in done]
    for job, result in zip(
        todo,
        progress_map(
            _sarsa_job, todo, args.workers, "Sarsa(lambda) runs", True, initializer=single_thread_torch
        ),
        strict=True,
    ):
        done[tuple(job)] = {**result, "job": list(job)}
        cache.write_text(json.dumps(list(done.values())))
    return [done[tuple(job)] for job in jobs]


def env_returns(results: list[dict]) -> np.ndarray:
    """(runs, training episodes): the environment's return of every training episode."""
    return np.array([[c["env_return"] for c in r["curve"]] for r in results])


def sarsa_summary(results: list[dict]) -> dict:
    first = [next((i + 1 for i, c in enumerate(r["curve"]) if c["reached"]), None) for r in results]
    returns = env_returns(results)
    return {
        "test_success": [r["test_success"] for r in results],
        "episodes_to_first_goal": first,
        "episodes_to_10_in_a_row": [episodes_to_solve(r["curve"]) for r in results],
        "final_env_return_last_20": float(returns[:, -20:].mean()),
        "seconds_per_run": float(np.mean([r["seconds"] for r in results])),
    }


def reinforcement(run: Path, args) -> dict:
    """Sarsa(lambda) on the learned reward, its calibration chosen by test success on the tuning
    seeds, then the chosen one and the environment's reward on the reporting seeds."""

    def jobs(kind: str, calibration: str, seed: int, test_seed: int) -> list[tuple]:
        return [
            (
                kind,
                calibration,
                str(run),
                seed + 1000 * s,
                test_seed,
                args.rl_episodes,
                args.test_episodes,
                AGENT,
            )
            for s in range(args.rl_seeds)
        ]

    tuning = {
        c: sarsa_summary(run_sarsa_jobs(jobs("learned", c, TUNE_RL_SEED, TUNE_TEST_SEED), args))
        for c in CALIBRATIONS
    }
    chosen = max(CALIBRATIONS, key=lambda c: np.mean(tuning[c]["test_success"]))  # ties: the first
    reported = run_sarsa_jobs(
        jobs("learned", chosen, RL_SEED, TEST_SEED) + jobs("sparse", "", RL_SEED, TEST_SEED), args
    )
    results = {"learned": reported[: args.rl_seeds], "sparse": reported[args.rl_seeds :]}
    curves = {kind: env_returns(mine) for kind, mine in results.items()}
    summary = {kind: sarsa_summary(mine) for kind, mine in results.items()}
    rows = []
    labelled = [(f"learned, calibrated on {c} (tuning seeds)", tuning[c]) for c in CALIBRATIONS]
    labelled += [
        (f'learned reward ("{INSTRUCTION}", calibrated on {chosen})', summary["learned"]),
        ("environment's reward (-1 a step)", summary["sparse"]),
    ]
    for label, s in labelled:
        rows.append(
            [
                label,
                f"{100 * np.mean(s['test_success']):.1f}%",
                _median(s["episodes_to_first_goal"]),
                _median(s["episodes_to_10_in_a_row"]),
                f"{s['final_env_return_last_20']:.1f}",
                f"{s['seconds_per_run']:.0f}",
            ]
        )
    table = Table(
        f"Sarsa(lambda) on MountainCar-v0: {args.rl_seeds} seeds x {args.rl_episodes} training episodes; "
        f"success over {args.test_episodes} greedy test episodes. The calibration is chosen on tuning "
        f"seeds (training resets from {TUNE_RL_SEED}, test from {TUNE_TEST_SEED}); the last two rows "
        f"are on reporting seeds (training resets from {RL_SEED}, test from {TEST_SEED})",
        [
            "trained on",
            "test success",
            "episodes to first goal (median)",
            "episodes to 10 goals in a row (median)",
            "env return, last 20 episodes",
            "seconds per run",
        ],
        rows,
    )
    summary = {**summary, "calibration": chosen, "tuning": tuning}
    return {"curves": curves, "summary": summary, "table": table}


def _mean(values: np.ndarray) -> str:
    return f"{values.mean():.2f}" if len(values) else "-"


def _median(values: list[int | None]) -> str:
    done = [v for v in values if v is not None]
    text = f"{np.median(done):.0f}" if done else "never"
    return text + (
        f" ({len(values) - len(done)} of {len(values)} never)" if len(done) < len(values) and done else ""
    )


def curves_figure(report: Report, out: Path, curves: dict[str, np.ndarray], args) -> None:
    figure, axis = plt.subplots(figsize=(6.5, 3.5))
    for kind, colour in (("learned", "tab:green"), ("sparse", "tab:red")):
        values = curves[kind]
        mean = values.mean(0)
        axis.plot(
            np.arange(1, len(mean) + 1),
            mean,
            color=colour,
            label="learned reward" if kind == "learned" else "environment's reward",
        )
        axis.fill_between(np.arange(1, len(mean) + 1), values.min(0), values.max(0), color=colour, alpha=0.15)
    axis.set_xlabel("training episode")
    axis.set_ylabel("environment return (-steps to the goal)")
    axis.legend()
    report.add_figure(
        out,
        "sarsa_curves.png",
        f"Fig. 6.4: Sarsa(lambda) learning curves, mean and range over {args.rl_seeds} seeds",
        figure,
    )


if __name__ == "__main__":
    main()
