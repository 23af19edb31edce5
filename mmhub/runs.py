"""The layout of a run folder, shared by training (which writes it) and evaluation (which reads it).

<run>/config.json, model.safetensors   the best-on-validation policy (mmhub.policy)
<run>/run.json                         family, dataset, suite, episode filter, splits
<run>/metrics.jsonl                    one JSON record per logged step and split
<run>/checkpoints/step-XXXXXXXX/       resumable checkpoints; `latest` names the newest
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

METRICS = "metrics.jsonl"
RUN_INFO = "run.json"
CHECKPOINTS = "checkpoints"
LATEST = "latest"
STARTED_FORMAT = "%Y-%m-%dT%H:%M:%S"  # run.json's "started", local time


def log_metrics(run: Path, record: dict[str, Any]) -> None:
    with open(Path(run) / METRICS, "a") as f:
        f.write(json.dumps(record) + "\n")


def read_metrics(run: str | Path) -> list[dict[str, Any]]:
    path = Path(run) / METRICS
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def read_run_info(run: str | Path) -> dict[str, Any]:
    """What `run.json` says (empty for a policy folder that is not a training run)."""
    path = Path(run) / RUN_INFO
    return json.loads(path.read_text()) if path.exists() else {}


def run_seconds(run: str | Path) -> float:
    """Wall time of a run: from run.json's start to its last metrics record (resumes included)."""
    started = time.mktime(time.strptime(read_run_info(run)["started"], STARTED_FORMAT))
    return (Path(run) / METRICS).stat().st_mtime - started


def write_run_info(run: Path, info: dict[str, Any]) -> None:
    (Path(run) / RUN_INFO).write_text(json.dumps(info, indent=2))


def latest_checkpoint(run: str | Path) -> Path | None:
    pointer = Path(run) / CHECKPOINTS / LATEST
    return Path(run) / CHECKPOINTS / pointer.read_text().strip() if pointer.exists() else None
