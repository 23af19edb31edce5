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
    options: dict[str, Any] | None = None,
    progress: bool = True,
) -> Path:
    """Record `episodes` expert episodes of `suite_name` at `root` (continuing it with `resume`)."""
    suite = SUITES.get(suite_name)()
    config = {"seed": seed, "options": dict(options or {})}
    recorder = DatasetRecorder(root, suite.schema, collect_config=config, resume=resume)
    if resume:  # the seeds and options of the original run, so resumed episodes match
        seed = recorder.collect_config.get("seed", seed)
        options = recorder.collect_config.get("options", options)
    start = recorder.num_episodes
    jobs = [(suite_name, i, episode_seed(seed, i), dict(options or {})) for i in range(start, episodes)]
    if not jobs:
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
    return recorder.root
