"""`mmhub demo`: the whole pipeline, small, on a local default (a few minutes on 2 cores)."""

from __future__ import annotations

import shutil
from pathlib import Path

from mmhub.collect import collect
from mmhub.evaluation import evaluate
from mmhub.training import train


def run_demo(out: Path, episodes: int = 30) -> Path:
    """Collect mountaincar, train BC on the episodes that reach the top, roll it out, report."""
    dataset = out / "dataset"
    if (dataset / "meta" / "info.json").exists() or dataset.with_name("dataset.recording").exists():
        collect("mountaincar", episodes, dataset, resume=dataset.exists())
    else:
        collect("mountaincar", episodes, dataset)
    run, report = out / "bc_run", out / "report"
    for stale in (run, report):
        shutil.rmtree(stale, ignore_errors=True)
    train("bc", dataset, run, overrides={"steps": "1500", "eval_every": "250"}, where={"behaviour": "top"})
    return evaluate(run, report, dataset=dataset, env="mountaincar", episodes=20)
