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
from mmhub.datasets.compaction import compact
from mmhub.datasets.format import read_episode_info, read_suite_info
from mmhub.datasets.recorder import DatasetRecorder
from mmhub.parallel import ordered_map
from mmhub.registry import SUITES
from mmhub.suite import Episode


def episode_seed(base_seed: int, episode_index: int) -> int:
    """Independent, reproducible per-episode seeds (resume gets the same ones)."""
    return int(np.random.SeedSequence([base_seed, episode_index]).generate_state(1)[0])


def batch_settings(config: dict[str, Any], episode_index: int) -> tuple[int, dict[str, Any]]:
    """The base seed and options of the batch episode `episode_index` belongs to."""
    seed, options = config.get("seed", 0), config.get("options", {})
    for batch in config.get("appended", []):
        if batch["from_episode"] <= episode_index:
            seed, options = batch["seed"], batch["options"]
    return seed, dict(options)


def batch_for(config: dict[str, Any], episode_index: int, suite=None) -> tuple[int, dict[str, Any]]:
    """The seed and options an episode was (or will be) recorded with, from the collect config
    (and the suite's grouping of episodes, `Suite.episode_job`, when a suite is given)."""
    seed, options = batch_settings(config, episode_index)
    if suite is None:
        return episode_seed(seed, episode_index), options
    episode, overrides = suite.episode_job(seed, episode_index, options)
    return episode, {**options, **overrides}


def dataset_schema(suite, collect_config: dict[str, Any]):
    """The schema a dataset was recorded with: its suite's, under its first batch's options."""
    return suite.schema_for(suite.options(collect_config.get("options", {}), "collect"))


def _record(job: tuple[str, int, int, dict[str, Any]]) -> tuple[int, Episode]:
    suite_name, index, seed, options = job
    return index, SUITES.get(suite_name)().record_episode(seed, **options)


def collect(
    suite_name: str,
    episodes: int,
    root: str | Path,
    *,
    seed: int | None = None,
    workers: int | None = None,
    resume: bool = False,
    append: bool = False,
    options: dict[str, Any] | None = None,
    progress: bool = True,
    executor: str = "processes",
    address: str | None = None,
) -> Path:
    """Record expert episodes of `suite_name` at `root` until it holds `episodes`.

    A new dataset starts from `seed` (default 0) and `options`. `resume` continues an interrupted
    collection with the seed and options its last batch was recorded with: a `seed` or an option
    that differs from those is refused (ValueError), never silently dropped. `append` adds the
    missing episodes to an existing dataset as a new batch with these options (e.g. 10 demos from a
    fixed start, then 7 with `variation`; the seed stays the dataset's unless given), and a later
    `resume` keeps each batch's options. A refused call writes nothing; a batch is recorded in the
    dataset together with its first episode. `executor` and `address` choose where the episodes
    are simulated (`mmhub.parallel.ordered_map`); this process writes them, in order, either way.
    """
    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {episodes}")
    suite = SUITES.get(suite_name)()
    # typed and checked before anything is written; the dataset records every collection option
    given = dict(options or {})
    typed = suite.options(given, "collect")
    parsed = typed.to_dict("collect")
    config = {"seed": 0 if seed is None else seed, "options": parsed}
    schema = suite.schema_for(typed)
    recorder = DatasetRecorder(root, schema, collect_config=config, resume=resume or append)
    recorder.schema = dataset_schema(suite, recorder.collect_config)  # its first batch's features
    start = recorder.num_episodes
    current_seed, current_options = batch_settings(recorder.collect_config, start)
    if append:
        if recorder.schema.names != schema.names:
            raise ValueError(
                f"{recorder.root} was recorded with the features {recorder.schema.names}; these options "
                f"record {schema.names}. A dataset keeps one set of features: record these to a new --root"
            )
        if start >= episodes:
            raise ValueError(
                f"{recorder.root} already holds {start} episodes; --append records episodes up to "
                f"--episodes, so give more than {start}"
            )
        recorder.add_batch(start, current_seed if seed is None else seed, parsed)
    elif start:
        conflicts = (
            [f"--seed {seed} (recorded with {current_seed})"] if seed not in (None, current_seed) else []
        )
        conflicts += [
            f"{key}={parsed[key]!r} (recorded with {current_options.get(key)!r})"
            for key in given
            if parsed[key] != current_options.get(key)
        ]
        if conflicts:
            raise ValueError(
                f"--resume continues {recorder.root} with the seed and options it was recorded with; "
                f"got {', '.join(conflicts)}. Use --append to record further episodes with new ones"
            )
    jobs = [(suite_name, i, *batch_for(recorder.collect_config, i, suite)) for i in range(start, episodes)]
    bar = tqdm(total=episodes, initial=start, desc=f"collect {suite_name}", unit="ep", disable=not progress)
    try:
        for index, episode in ordered_map(_record, jobs, workers, executor=executor, address=address):
            written = recorder.append(episode)
            assert written == index, f"episode {index} was written as {written}"
            bar.update(1)
    finally:
        bar.close()
    compact(recorder.root, progress=progress)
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
