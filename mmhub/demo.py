"""`mmhub demo`: the whole pipeline, small, on a local default (a few minutes on 2 cores)."""

from __future__ import annotations

import shutil
from pathlib import Path

from mmhub.collect import collect
from mmhub.evaluation import evaluate
from mmhub.training import train


def run_demo(out: Path, episodes: int = 30) -> Path:
    """Collect mountaincar, train BC on the episodes that reach the top and a small reward model on
    all of them, roll BC out with the reward model scoring each rollout against its instruction,
    and report (the reward model's own report shows its matching vs non-matching separation)."""
    dataset = out / "dataset"
    if (dataset / "meta" / "info.json").exists() or dataset.with_name("dataset.recording").exists():
        collect("mountaincar", episodes, dataset, resume=dataset.exists())
    else:
        collect("mountaincar", episodes, dataset)
    run, report = out / "bc_run", out / "report"
    reward_run, reward_report = out / "reward_run", out / "reward_report"
    for stale in (run, report, reward_run, reward_report):
        shutil.rmtree(stale, ignore_errors=True)
    train("bc", dataset, run, overrides={"steps": "1500", "eval_every": "250"}, where={"behaviour": "top"})
    train("reward", dataset, reward_run, overrides={"steps": "200", "eval_every": "50"})
    print(f"reward model report: {evaluate(reward_run, reward_report, dataset=dataset)}")
    return evaluate(run, report, dataset=dataset, env="mountaincar", episodes=20, reward=reward_run)
