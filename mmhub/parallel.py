"""Jobs in worker processes, results in job order: the one pool loop collection, rollouts and the
research scripts share. Spawned workers build their own simulator and GL context from scratch."""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

from tqdm import tqdm

J = TypeVar("J")
R = TypeVar("R")


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)))


def ordered_map(
    function: Callable[[J], R], jobs: Sequence[J], workers: int | None = None, initializer=None
) -> Iterator[R]:
    """`function` over `jobs` in `workers` spawned processes (in this one when 1), yielding the
    results in job order as they become available. `function` must be importable (module level)."""
    workers = min(workers or default_workers(), max(len(jobs), 1))
    if workers == 1:
        if initializer is not None:
            initializer()
        yield from map(function, jobs)
        return
    pool = mp.get_context("spawn").Pool(workers, initializer=initializer)
    try:
        yield from pool.imap(function, jobs)
    finally:
        pool.terminate()


def single_thread_torch() -> None:
    """Worker initializer: one simulation per core, so torch must not spread over the others."""
    import torch

    torch.set_num_threads(1)


def progress_map(
    function: Callable[[J], R],
    jobs: Sequence[J],
    workers: int | None,
    desc: str,
    progress: bool = True,
    **kw: Any,
) -> list[R]:
    """`ordered_map` with a progress bar, collected into a list."""
    return list(
        tqdm(ordered_map(function, jobs, workers, **kw), total=len(jobs), desc=desc, disable=not progress)
    )
