"""`mmhub eval`: offline metrics on held-out episodes and closed-loop rollouts in a suite.

`rollout` is the one function every acting family is evaluated with (robomimic's habit), so
success rates mean the same thing for all of them.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from mmhub.datasets.hub import resolve_dataset
from mmhub.datasets.loading import FrameTable, WindowedDataset, iterate_batches
from mmhub.parallel import progress_map, single_thread_torch
from mmhub.policy import Policy, load_policy
from mmhub.registry import SUITES
from mmhub.reports import Report, Table, write_report
from mmhub.runs import read_metrics, read_run_info

# Rollout seeds come in two ranges that never meet: reported numbers from [EVAL_SEED, +SEED_SPAN)
# (the default), anything tuned on [TUNING_SEED, +SEED_SPAN). Collected episodes use 32-bit hashes of
# (base seed, index), so a recorded scene and a rollout practically never share a seed.
EVAL_SEED = 1_000_000
TUNING_SEED = 2_000_000
SEED_SPAN = 1_000_000


def seed_range(first: int, count: int = 1) -> str:
    """Which range rollout seeds first..first+count-1 fall in: "reporting", "tuning" or "other"."""
    for name, start in (("reporting", EVAL_SEED), ("tuning", TUNING_SEED)):
        if start <= first and first + count <= start + SEED_SPAN:
            return name
    return "other"


@dataclass
class RolloutResult:
    seed: int
    success: bool
    episode_return: float
    length: int
    states: np.ndarray = field(repr=False)
    options: dict[str, Any] = field(default_factory=dict)  # the env options it ran with
    info: dict[str, Any] = field(default_factory=dict)  # the env's info after the last step
    task: str = ""  # the instruction the policy was given
    # per step, the observation features asked for by `record` and the action taken: (steps, dim)
    trajectory: dict[str, np.ndarray] = field(default_factory=dict, repr=False)


def rollout(
    policy: Policy | str | Path,
    suite_name: str,
    episodes: int,
    seed: int = EVAL_SEED,
    max_steps: int | None = None,
    progress: bool = True,
    workers: int = 1,
    overrides: dict[str, str] | None = None,
    record: tuple[str, ...] = (),
    **env_options: Any,
) -> list[RolloutResult]:
    """Run `policy` (or the policy saved in a run folder) closed-loop for `episodes` seeded episodes
    of `suite_name`. With `workers` > 1 the episodes run in that many processes, each on its own
    copy of the policy, in chunks of consecutive seeds; the results are the same as with one.
    `record` names observation features kept per step in each result's `trajectory` (with the
    actions), e.g. for a reward model to score."""
    if workers <= 1 or episodes <= 1:
        if not isinstance(policy, Policy):
            policy = load_policy(policy, overrides)
        return _rollout_seeds(
            policy, suite_name, range(seed, seed + episodes), max_steps, progress, env_options, record
        )
    with tempfile.TemporaryDirectory(prefix="mmhub-rollout-") as tmp:
        if isinstance(policy, Policy):
            policy = policy.save_pretrained(Path(tmp) / "policy")
        chunk = -(-episodes // (workers * 4))  # a few chunks per worker balance uneven episode lengths
        jobs = [
            (
                str(policy),
                overrides,
                suite_name,
                first,
                min(chunk, seed + episodes - first),
                max_steps,
                env_options,
                record,
            )
            for first in range(seed, seed + episodes, chunk)
        ]
        chunks = progress_map(
            _rollout_chunk,
            jobs,
            workers,
            f"rollout {suite_name} x{chunk}",
            progress,
            initializer=single_thread_torch,
        )
    return [r for results in chunks for r in results]


def _rollout_chunk(job) -> list[RolloutResult]:
    run, overrides, suite_name, first, count, max_steps, env_options, record = job
    with torch.no_grad():
        policy = load_policy(run, overrides)
        seeds = range(first, first + count)
        return _rollout_seeds(policy, suite_name, seeds, max_steps, False, env_options, record)


def _rollout_seeds(
    policy: Policy,
    suite_name: str,
    seeds: range,
    max_steps: int | None,
    progress: bool,
    env_options: dict,
    record: tuple[str, ...] = (),
) -> list[RolloutResult]:
    suite = SUITES.get(suite_name)()
    max_steps = max_steps or suite.step_limit(env_options)
    # images when the policy or the reward model scoring the rollout reads them
    wanted = (*policy.config.input_features, *record)
    env = suite.make_env(render=any(k.startswith("observation.images") for k in wanted), **env_options)
    results = []
    for seed in tqdm(seeds, desc=f"rollout {suite_name}", unit="ep", disable=not progress):
        observation = env.reset(seed=seed)
        policy.reset()
        task = observation.get("task", "")
        states, total, steps, info = [observation["observation.state"]], 0.0, 0, {}
        kept: dict[str, list] = {key: [] for key in (*record, "action")} if record else {}
        for steps in range(1, max_steps + 1):  # noqa: B007 - the count is the episode length
            action = policy.select_action(observation)
            for key in record:
                kept[key].append(np.asarray(observation[key]))
            if record:
                kept["action"].append(env.executed_action(action))
            result = env.step(action)
            observation, info = result.observation, result.info
            states.append(observation["observation.state"])
            total += result.reward
            if result.done:
                break
        trajectory = {key: np.stack(values) for key, values in kept.items()}
        results.append(
            RolloutResult(
                seed, env.success(), total, steps, np.stack(states), dict(env_options), info, task, trajectory
            )
        )
    env.close()
    return results


def evaluation_samples(policy: Policy, table: FrameTable, episodes: list[int]):
    """The samples of `episodes` a family is evaluated on: its windows, then its `select_samples`."""
    windows = WindowedDataset(table, policy.config.windows(), episodes, pad=policy.config.pad_windows)
    return policy.select_samples(windows, "test")


@torch.no_grad()
def evaluate_loss(policy: Policy, dataset: WindowedDataset, batch_size: int) -> dict[str, float]:
    """Frame-weighted mean of every loss term over a split, in eval mode."""
    from accelerate.utils import send_to_device

    policy.eval()
    device = next(policy.parameters()).device
    totals: dict[str, float] = {}
    count = 0
    for batch in iterate_batches(dataset, batch_size, shuffle=False, seed=0):
        n = len(batch["index"])
        for key, value in policy(send_to_device(batch, device)).items():
            totals[key] = totals.get(key, 0.0) + float(value) * n
        count += n
    return {k: v / max(count, 1) for k, v in totals.items()}


def _loss_curve(report: Report, run: Path, out: Path) -> None:
    import matplotlib.pyplot as plt

    records = read_metrics(run)
    if not any(r.get("split") == "val" for r in records):
        return
    figure, axis = plt.subplots(figsize=(6, 3.5))
    for split in ("train", "val"):
        points = [(r["step"], r["loss"]) for r in records if r.get("split") == split and "loss" in r]
        if points:
            axis.plot(*zip(*points, strict=True), marker="o", label=split)
    axis.set_xlabel("step")
    axis.set_ylabel("loss")
    axis.set_yscale("log")
    axis.legend()
    report.add_figure(out, "loss_curve.png", "Training and validation loss", figure)


def _rollout_plot(report: Report, results: list[RolloutResult], out: Path, names: list[str]) -> None:
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 3.5))
    for r in results:
        axis.plot(r.states[:, 0], color="tab:green" if r.success else "tab:red", alpha=0.7)
    axis.set_xlabel("step")
    axis.set_ylabel(names[0] if names else "observation.state[0]")
    axis.set_title("green: success, red: failure")
    report.add_figure(out, "rollouts.png", "Closed-loop rollouts", figure)


def auroc(scores: np.ndarray, positive: np.ndarray) -> float:
    """Area under the ROC curve of `scores` as a detector of `positive` (nan with one class only)."""
    from sklearn.metrics import roc_auc_score

    positive = np.asarray(positive, dtype=bool)
    if positive.all() or not positive.any():
        return float("nan")
    return float(roc_auc_score(positive, scores))


def _score_rollouts(report: Report, scorer, results: list[RolloutResult], out: Path) -> None:
    """The reward model's score of each rollout against its instruction, beside the suite's success,
    and the AUROC of that score as a success detector."""
    import matplotlib.pyplot as plt

    rewards = scorer.score([r.trajectory for r in results], [r.task for r in results])
    success = np.array([r.success for r in results])
    for record, value in zip(report.metrics["rollouts"], rewards, strict=True):
        record["reward"] = float(value)
    detector_auroc = auroc(rewards, success)
    report.metrics["reward_auroc"] = detector_auroc
    mean = lambda values: float(values.mean()) if len(values) else float("nan")  # noqa: E731
    report.tables.append(
        Table(
            "Reward model's score of each rollout against its instruction",
            [
                "rollouts",
                "successes",
                "mean reward (success)",
                "mean reward (failure)",
                "AUROC as a success detector",
            ],
            [
                [
                    len(results),
                    int(success.sum()),
                    mean(rewards[success]),
                    mean(rewards[~success]),
                    detector_auroc,
                ]
            ],
        )
    )
    figure, axis = plt.subplots(figsize=(5, 3))
    jitter = np.random.default_rng(0).uniform(-0.15, 0.15, len(rewards))
    axis.scatter(success.astype(float) + jitter, rewards, c=np.where(success, "tab:green", "tab:red"), s=14)
    axis.set_xticks([0, 1], ["failure", "success"])
    axis.set_ylabel("reward")
    report.add_figure(out, "rollout_rewards.png", "Reward of each rollout by the suite's success", figure)


def evaluate(
    run: str | Path,
    out: str | Path,
    dataset: str | Path | None = None,
    env: str | None = None,
    episodes: int = 10,
    seed: int = EVAL_SEED,
    endpoint: str | None = None,
    progress: bool = True,
    env_options: dict[str, Any] | None = None,
    overrides: dict[str, str] | None = None,
    workers: int = 1,
    reward: str | Path | None = None,
) -> Path:
    """Evaluate the policy in `run`; write metrics.json, report.md and report.html to `out`.

    `overrides` change config fields for this evaluation only (the run folder is not touched);
    `workers` > 1 runs the rollouts in that many processes; `reward`, a trained reward model's run,
    scores every rollout against its instruction, next to the suite's success."""
    run, out = Path(run), Path(out)
    if dataset is None and env is None:
        raise ValueError("nothing to evaluate on: give --dataset and/or --env")
    suite = SUITES.get(env)() if env is not None else None
    if suite is not None:
        suite.options(env_options or {}, "env")  # a bad option is refused before anything is loaded
    policy = load_policy(run, overrides)
    scorer = load_policy(reward) if reward is not None else None
    if scorer is not None and not hasattr(scorer, "score"):
        raise ValueError(f"--reward {reward} holds a {scorer.name} policy, not a reward model")
    if scorer is not None and env is None:
        raise ValueError("--reward scores rollouts: give --env too")
    info = read_run_info(run)
    report = Report(title=f"{policy.name} evaluation of {run.name}")
    report.metrics["family"] = policy.name
    out.mkdir(parents=True, exist_ok=True)
    if dataset is not None:
        root = resolve_dataset(dataset, endpoint=endpoint)
        table = FrameTable(root, keys=list(policy.config.windows()))
        held_out = info.get("splits", {}).get("test") if Path(info.get("dataset", "")) == root else None
        episodes_used = held_out or list(range(table.num_episodes))
        held = evaluation_samples(policy, table, episodes_used)
        losses = policy.evaluate_offline(held) or evaluate_loss(policy, held, policy.config.batch_size)
        report.metrics["offline"] = {"episodes": episodes_used, **losses}
        split = "held-out test split" if held_out else "all episodes"
        report.tables.append(
            Table(
                f"Offline metrics ({split} of {root.name})",
                ["metric", "value"],
                [[k, v] for k, v in losses.items()],
            )
        )
        policy.report_offline(held, report, out)
        _loss_curve(report, run, out)
    if suite is not None:
        results = []
        with torch.no_grad():
            for options in suite.rollout_conditions(env_options or {}):
                results += rollout(
                    policy if workers <= 1 else run,
                    env,
                    episodes,
                    seed=seed,
                    progress=progress,
                    workers=workers,
                    overrides=overrides,
                    record=tuple(k for k in scorer.config.input_features if k != "action") if scorer else (),
                    **options,
                )
        success_rate = float(np.mean([r.success for r in results]))
        report.metrics.update(
            {
                "suite": env,
                "env_options": env_options or {},
                "config_overrides": overrides or {},
                "first_seed": seed,
                "seed_range": seed_range(seed, episodes),
                "episodes": episodes,
                "success_rate": success_rate,
                "mean_return": float(np.mean([r.episode_return for r in results])),
                "mean_length": float(np.mean([r.length for r in results])),
                "rollouts": [
                    {
                        "seed": r.seed,
                        "success": r.success,
                        "return": r.episode_return,
                        "length": r.length,
                        "options": r.options,
                        "task": r.task,
                        **{k: v for k, v in r.info.items() if isinstance(v, int | float | str | bool)},
                    }
                    for r in results
                ],
            }
        )
        report.tables.append(
            Table(
                f"Closed-loop rollouts in {env}",
                ["model", "suite", "episodes", "success rate", "mean return", "mean length"],
                [
                    [
                        policy.name,
                        env,
                        episodes,
                        f"{100 * success_rate:.1f}%",
                        report.metrics["mean_return"],
                        report.metrics["mean_length"],
                    ]
                ],
            )
        )
        report.notes.append(
            f"Rollout seeds {seed:,}-{seed + episodes - 1:,} ({seed_range(seed, episodes)} range; reported "
            f"numbers come from {EVAL_SEED:,}+, tuning uses {TUNING_SEED:,}+, never the same seeds)."
        )
        if scorer is not None:
            _score_rollouts(report, scorer, results, out)
        names = suite.schema["observation.state"].names or []
        _rollout_plot(report, results, out, list(names))
        suite.report_rollouts(report, results, out)
    return write_report(report, out)
