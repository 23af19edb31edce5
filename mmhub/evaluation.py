"""`mmhub eval`: offline metrics on held-out episodes and closed-loop rollouts in a suite.

`rollout` is the one function every acting family is evaluated with (robomimic's habit), so
success rates mean the same thing for all of them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from mmhub.datasets import FrameTable, WindowedDataset, resolve_dataset
from mmhub.policy import Policy, load_policy
from mmhub.registry import SUITES
from mmhub.reports import Report, Table, write_report
from mmhub.training import RUN_INFO, evaluate_loss, read_metrics

EVAL_SEED = 1_000_000  # rollout seeds start far from the collection seeds


@dataclass
class RolloutResult:
    seed: int
    success: bool
    episode_return: float
    length: int
    states: np.ndarray = field(repr=False)
    options: dict[str, Any] = field(default_factory=dict)  # the env options it ran with
    info: dict[str, Any] = field(default_factory=dict)  # the env's info after the last step


def rollout(
    policy: Policy,
    suite_name: str,
    episodes: int,
    seed: int = EVAL_SEED,
    max_steps: int | None = None,
    progress: bool = True,
    **env_options: Any,
) -> list[RolloutResult]:
    """Run `policy` closed-loop for `episodes` seeded episodes of `suite_name`."""
    suite = SUITES.get(suite_name)()
    max_steps = max_steps or suite.max_steps
    env = suite.make_env(
        render=any(k.startswith("observation.images") for k in policy.config.input_features), **env_options
    )
    results = []
    for i in tqdm(range(episodes), desc=f"rollout {suite_name}", unit="ep", disable=not progress):
        observation = env.reset(seed=seed + i)
        policy.reset()
        states, total, steps, info = [observation["observation.state"]], 0.0, 0, {}
        for steps in range(1, max_steps + 1):  # noqa: B007 - the count is the episode length
            result = env.step(policy.select_action(observation))
            observation, info = result.observation, result.info
            states.append(observation["observation.state"])
            total += result.reward
            if result.done:
                break
        results.append(
            RolloutResult(seed + i, env.success(), total, steps, np.stack(states), dict(env_options), info)
        )
    env.close()
    return results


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
) -> Path:
    """Evaluate the policy in `run`; write metrics.json, report.md and report.html to `out`."""
    run, out = Path(run), Path(out)
    if dataset is None and env is None:
        raise ValueError("nothing to evaluate on: give --dataset and/or --env")
    policy = load_policy(run)
    info = json.loads((run / RUN_INFO).read_text()) if (run / RUN_INFO).exists() else {}
    report = Report(title=f"{policy.name} evaluation of {run.name}")
    report.metrics["family"] = policy.name
    out.mkdir(parents=True, exist_ok=True)
    if dataset is not None:
        root = resolve_dataset(dataset, endpoint=endpoint)
        table = FrameTable(root, keys=list(policy.config.windows()))
        held_out = info.get("splits", {}).get("test") if Path(info.get("dataset", "")) == root else None
        episodes_used = held_out or list(range(table.num_episodes))
        windows = WindowedDataset(
            table, policy.config.windows(), episodes_used, pad=policy.config.pad_windows
        )
        held = policy.select_samples(windows, "test")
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
    if env is not None:
        suite = SUITES.get(env)()
        results = []
        with torch.no_grad():
            for options in suite.rollout_conditions(env_options or {}):
                results += rollout(policy, env, episodes, seed=seed, progress=progress, **options)
        success_rate = float(np.mean([r.success for r in results]))
        report.metrics.update(
            {
                "suite": env,
                "env_options": env_options or {},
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
        names = suite.schema["observation.state"].names or []
        _rollout_plot(report, results, out, list(names))
        suite.report_rollouts(report, results, out)
    return write_report(report, out)
