"""`mmhub collect`: run a suite's scripted expert in worker processes, record one dataset.

Simulation runs in parallel; the main process is the only writer and appends episodes in
episode-index order, so a dataset is the same whatever the number of workers, and every episode
it holds is finished (see `mmhub.recorder`).
"""

from __future__ import annotations

import multiprocessing as mp
import os
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mmhub.recorder import DatasetRecorder
from mmhub.registry import SUITES
from mmhub.suite import Episode


def episode_seed(base_seed: int, episode_index: int) -> int:
    """Independent, reproducible per-episode seeds (resume gets the same ones)."""
    return int(np.random.SeedSequence([base_seed, episode_index]).generate_state(1)[0])


def batch_for(config: dict[str, Any], episode_index: int) -> tuple[int, dict[str, Any]]:
    """The seed and options an episode was (or will be) recorded with, from the collect config."""
    seed, options = config.get("seed", 0), config.get("options", {})
    for batch in config.get("appended", []):
        if batch["from_episode"] <= episode_index:
            seed, options = batch["seed"], batch["options"]
    return episode_seed(seed, episode_index), dict(options)


def _record(job: tuple[str, int, int, dict[str, Any]]) -> tuple[int, Episode]:
    suite_name, index, seed, options = job
    suite = SUITES.get(suite_name)()
    return index, suite.record_episode(seed, **options)


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)))


def collect(
    suite_name: str,
    episodes: int,
    root: str | Path,
    *,
    seed: int = 0,
    workers: int | None = None,
    resume: bool = False,
    append: bool = False,
    options: dict[str, Any] | None = None,
    progress: bool = True,
) -> Path:
    """Record expert episodes of `suite_name` at `root` until it holds `episodes`.

    `resume` continues an interrupted collection with the seeds and options it was started with;
    `append` adds the missing episodes to an existing dataset with new options (e.g. 10 demos from
    a fixed start, then 7 with `variation`), and a later `resume` keeps each batch's options.
    """
    suite = SUITES.get(suite_name)()
    config = {"seed": seed, "options": dict(options or {})}
    recorder = DatasetRecorder(root, suite.schema, collect_config=config, resume=resume or append)
    start = recorder.num_episodes
    if append:
        recorder.add_batch(start, seed, dict(options or {}))
    jobs = [(suite_name, i, *batch_for(recorder.collect_config, i)) for i in range(start, episodes)]
    if not jobs:
        write_card(recorder.root)
        return recorder.root
    workers = min(workers or default_workers(), len(jobs))
    bar = tqdm(total=episodes, initial=start, desc=f"collect {suite_name}", unit="ep", disable=not progress)
    if workers == 1:
        results = map(_record, jobs)
        pool = None
    else:
        # spawn: each worker builds its own simulator and GL context from scratch
        pool = mp.get_context("spawn").Pool(workers)
        results = pool.imap(_record, jobs)
    try:
        for index, episode in results:
            written = recorder.append(episode)
            assert written == index, f"episode {index} was written as {written}"
            bar.update(1)
    finally:
        bar.close()
        if pool is not None:
            pool.terminate()
    write_card(recorder.root)
    return recorder.root


def write_card(root: Path) -> None:
    """The dataset card (`README.md`), as `mmhub publish` would upload it."""
    from mmhub.hub import render_card

    (root / "README.md").write_text(render_card(root))
