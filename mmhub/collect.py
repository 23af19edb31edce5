"""`mmhub collect`: run a suite's scripted expert in worker processes, record one dataset.

Simulation runs in parallel; the main process is the only writer and appends episodes in
episode-index order, so a dataset is the same whatever the number of workers, and every episode
it holds is finished (see `mmhub.datasets.recorder`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mmhub.datasets.card import write_card
from mmhub.datasets.format import read_episode_info, read_suite_info
from mmhub.datasets.recorder import DatasetRecorder
from mmhub.parallel import ordered_map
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
    return index, SUITES.get(suite_name)().record_episode(seed, **options)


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
    # typed and checked before anything is written; the dataset records every collection option
    parsed = suite.options(options, "collect").to_dict("collect")
    config = {"seed": seed, "options": parsed}
    recorder = DatasetRecorder(root, suite.schema, collect_config=config, resume=resume or append)
    start = recorder.num_episodes
    if append:
        recorder.add_batch(start, seed, parsed)
    jobs = [(suite_name, i, *batch_for(recorder.collect_config, i)) for i in range(start, episodes)]
    bar = tqdm(total=episodes, initial=start, desc=f"collect {suite_name}", unit="ep", disable=not progress)
    try:
        for index, episode in ordered_map(_record, jobs, workers):
            written = recorder.append(episode)
            assert written == index, f"episode {index} was written as {written}"
            bar.update(1)
    finally:
        bar.close()
    write_card(recorder.root)
    return recorder.root


def collect_batches(
    suite_name: str,
    root: str | Path,
    batches: list[tuple[int, dict[str, Any]]],
    *,
    seed: int = 0,
    workers: int | None = None,
    progress: bool = True,
) -> Path:
    """A dataset made of batches with their own options, e.g. `[(10, {}), (17, {"variation": True})]`:
    10 episodes from the first options, then appended up to 17 with the second (the research's
    "10 fixed + 7 varied"). Resumable: run it again and it completes whichever batch is unfinished."""
    root = Path(root)
    for i, (total, options) in enumerate(batches):
        started = _batch_started(root, i)
        have = len(read_episode_info(root)) if root.exists() else 0
        if started and have >= total:
            continue
        collect(
            suite_name,
            total,
            root,
            seed=seed,
            workers=workers,
            resume=started,
            append=not started and i > 0,
            options=options,
            progress=progress,
        )
    return root


def _batch_started(root: Path, index: int) -> bool:
    """Whether batch `index` of a `collect_batches` dataset has begun (its options are recorded)."""
    if not root.exists():
        return False
    return index == 0 or len(read_suite_info(root).get("collect", {}).get("appended", [])) >= index
