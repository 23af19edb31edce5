"""What a describe demonstration costs, per task, measured in one process:

1. seconds per recorded episode with the overview camera (what `mmhub collect describe` spends on
   one episode, dataset writing excluded) and the same expert without the camera (the physics and
   the expert's IK alone), as a ratio: the camera's share;
2. episodes per hour per task on this machine's two cores (two collect workers, one per core).

    .venv/bin/python scripts/bench_describe.py
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from mmhub.envs import get_suite
from mmhub.envs.describe.language import TASKS

SEED = 5_000_000
CORES = 2


def seconds_per_episode(task: str, episodes: int, camera: bool) -> tuple[float, float]:
    """Mean wall seconds and frames of one expert episode of `task` (arms alternating)."""
    from mmhub.envs.describe.env import DescribeEnv

    suite = get_suite("describe")
    env = None if camera else DescribeEnv()
    seconds, frames = [], []
    for k in range(episodes):
        agent = ("left", "right")[k % 2]
        start = time.perf_counter()
        if camera:
            frames.append(len(suite.record_episode(SEED + k, task=task, agent=agent).frames))
        else:
            env.configure(task=task, agent=agent)
            env.reset(SEED + k)
            steps = 0
            for joints, grips in env.expert_plan():
                env.step(np.concatenate([joints, grips]))
                steps += 1
            frames.append(steps + 1)
        seconds.append(time.perf_counter() - start)
    return float(np.mean(seconds)), float(np.mean(frames))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=4, help="per task (the first builds the env)")
    parser.add_argument("--smoke", action="store_true", help="1 pick: the code path in seconds")
    args = parser.parse_args()
    tasks, episodes = (("pick",), 1) if args.smoke else (TASKS, args.episodes)
    print(f"{'task':<10} {'frames':>7} {'s/episode':>10} {'no camera':>10} {'camera':>13} {'episodes/h':>11}")
    for task in tasks:
        seconds_per_episode(task, 1, camera=True)  # builds and warms the cached env
        with_camera, frames = seconds_per_episode(task, episodes, camera=True)
        without, _ = seconds_per_episode(task, episodes, camera=False)
        per_hour = CORES * 3600 / with_camera
        print(
            f"{task:<10} {frames:>7.0f} {with_camera:>10.2f} {without:>10.2f} "
            f"{with_camera / without:>12.2f}x {per_hour:>11.0f}"
        )
    print(f"episodes/h: {CORES} workers, one per core, at the single-process rate (no contention counted)")


if __name__ == "__main__":
    main()
