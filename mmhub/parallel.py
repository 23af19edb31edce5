"""Jobs in worker processes, results in job order: the one pool loop collection, rollouts and the
research scripts share. Spawned workers build their own simulator and GL context from scratch.

Two executors run the jobs: local spawned processes (`"processes"`, the default), or Ray tasks
(`"ray"`) on the cluster at `address` (a local one, started and stopped here, when none is given
and none is running). Either way the caller receives the results in job order, so what it builds
from them does not depend on where the jobs ran."""

from __future__ import annotations

import multiprocessing as mp
import os
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

from tqdm import tqdm

J = TypeVar("J")
R = TypeVar("R")


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)))


EXECUTORS = ("processes", "ray")


def ordered_map(
    function: Callable[[J], R],
    jobs: Sequence[J],
    workers: int | None = None,
    initializer=None,
    executor: str = "processes",
    address: str | None = None,
) -> Iterator[R]:
    """`function` over `jobs` in `workers` spawned processes (in this one when 1), or as Ray tasks
    (see module doc), yielding the results in job order as they become available. `function` must
    be importable (module level)."""
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if executor == "ray":
        yield from _ray_map(function, jobs, workers, initializer, address)
        return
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


def _ray_map(function, jobs, workers, initializer, address) -> Iterator:
    """Ray tasks, at most two per cluster CPU in flight (results wait in the object store until the
    caller takes them in order)."""
    # a cluster started here runs no dashboard, so no metrics agent: not trying to reach one spares
    # an error per worker; nor does it hide GPUs (the default Ray warns it will change)
    os.environ.setdefault("RAY_enable_metrics_collection", "0")
    os.environ.setdefault("RAY_ACCEL_ENV_VAR_OVERRIDE_ON_ZERO", "0")
    import logging

    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(
            address=address,
            num_cpus=None if address else workers or default_workers(),
            include_dashboard=False,
            log_to_driver=False,
            logging_level=logging.WARNING,
            runtime_env={"env_vars": _forwarded_env()},
        )
    try:
        task = ray.remote(num_cpus=1)(_ray_call)
        window = 2 * max(1, int(ray.cluster_resources().get("CPU", 1)))
        pending: deque = deque()
        for job in jobs:
            pending.append(task.remote(function, initializer, job))
            if len(pending) >= window:
                yield ray.get(pending.popleft())
        while pending:
            yield ray.get(pending.popleft())
    finally:
        if started:
            ray.shutdown()


_INITIALIZED: set = set()  # initializers already run in this (Ray worker) process


def _ray_call(function, initializer, job):
    if initializer is not None and initializer not in _INITIALIZED:
        initializer()
        _INITIALIZED.add(initializer)
    return function(job)


def _forwarded_env() -> dict[str, str]:
    """What a job's results depend on besides its arguments: the renderer and thread settings."""
    names = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "HF_HUB_OFFLINE", "SVT_LOG", "OMP_NUM_THREADS")
    return {name: os.environ[name] for name in names if name in os.environ}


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
