"""Benchmark: collection episodes/s with 1 and 2 local worker processes and on a local Ray cluster.

Each executor records the same episodes (same suite, seed and count) into a dataset of its own in
one process run; rates are ratios against one local worker, and the datasets are compared file by
file (they must be identical, whichever executor simulated them). The Ray row includes starting
and stopping the local cluster, as a user's `--executor ray` run does.

    .venv/bin/python scripts/bench_collect.py [--suite insertion] [--episodes 6]
    .venv/bin/python scripts/bench_collect.py --smoke   # mountaincar, 1 episode
"""

from __future__ import annotations

import argparse
import hashlib
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")

from mmhub.collect import collect  # noqa: E402

EXECUTORS = (("processes", 1), ("processes", 2), ("ray", 2))


def digest(root: Path) -> str:
    files = sorted(p for p in root.rglob("*") if p.is_file())
    return hashlib.sha256(
        b"".join(str(p.relative_to(root)).encode() + p.read_bytes() for p in files)
    ).hexdigest()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="insertion")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--smoke", action="store_true", help="mountaincar, 1 episode")
    args = parser.parse_args()
    if args.smoke:
        args.suite, args.episodes = "mountaincar", 1
    print(f"{args.suite}: {args.episodes} episodes per executor, seed 0")
    print(f"{'executor':>10s} {'workers':>7s} {'seconds':>8s} {'episodes/s':>11s} {'ratio':>6s}")
    rates, digests = {}, set()
    with tempfile.TemporaryDirectory() as tmp:
        for executor, workers in EXECUTORS:
            root = Path(tmp) / f"{executor}-{workers}" / "ds"  # one leaf name: the cards match too
            start = time.perf_counter()
            collect(args.suite, args.episodes, root, workers=workers, executor=executor, progress=False)
            seconds = time.perf_counter() - start
            rate = rates[(executor, workers)] = args.episodes / seconds
            digests.add(digest(root))
            ratio = rate / rates[EXECUTORS[0]]
            print(f"{executor:>10s} {workers:7d} {seconds:8.1f} {rate:11.3f} {ratio:5.2f}x")
    print("datasets identical across executors:", "yes" if len(digests) == 1 else "NO")
    if len(digests) != 1:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
