"""What a tabletop frame costs, measured in one process, as ratios against the bare step:

1. env.step of the expert's pick without balls (1.00x), with the balls (the unused cups and their
   balls frozen, the default, or simulated), with the overview camera
   at a few resolutions, and a whole recorded pick + pour into a LeRobot dataset;
2. tasks (pick + pour) per hour on this machine with `mmhub collect` and its default workers.

    .venv/bin/python scripts/bench_tabletop.py
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from mmhub.collect import collect

SEED = 5_000_000


def expert_steps_per_second(scenes: int, **env_options) -> float:
    """Control steps per second of the expert's pick, env.step only (reset excluded)."""
    from mmhub.envs.tabletop.env import TabletopEnv
    from mmhub.envs.tabletop.expert import TabletopExpert

    env = TabletopEnv(**env_options)
    steps, seconds = 0, 0.0
    try:
        for k in range(scenes):
            env.reset(SEED + k)
            expert = TabletopExpert(env.world, env.expert_rng)
            plan = list(expert.pick(env.plan.cup))  # IK planned ahead: only the step is timed
            start = time.perf_counter()
            for joints, grip in plan:
                env.step(np.concatenate([joints, [grip]]))
            seconds += time.perf_counter() - start
            steps += len(plan)
    finally:
        env.close()
    return steps / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=3)
    parser.add_argument("--tasks", type=int, default=6, help="pick + pour tasks collected for the rate")
    parser.add_argument("--smoke", action="store_true", help="1 scene, 1 task: the code path in seconds")
    args = parser.parse_args()
    scenes, tasks = (1, 1) if args.smoke else (args.scenes, args.tasks)

    rows = [
        ("no balls", {"balls_per_cup": 0}),
        ("6 balls, unused cups simulated", {"freeze_unused": False}),
        ("6 balls per cup", {}),
    ]
    rows += [
        (f"+ overview {h}x{w}", {"render": True, "image_size": (h, w)}) for h, w in ((144, 256), (90, 160))
    ]
    import mmhub.envs.tabletop.env as tabletop_env

    schema_size, base = tabletop_env.IMAGE_SIZE, None
    print(f"{'condition':<32} {'steps/s':>8} {'ratio':>6}")
    for label, options in rows:
        tabletop_env.IMAGE_SIZE = options.pop("image_size", schema_size)  # the camera the env builds
        rate = expert_steps_per_second(scenes, **options)
        base = base or rate
        print(f"{label:<32} {rate:8.2f} {rate / base:6.2f}")
    tabletop_env.IMAGE_SIZE = schema_size

    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        collect("tabletop", 2 * tasks, Path(tmp) / "ds", seed=SEED, progress=False)
        seconds = time.perf_counter() - start
    print(
        f"recorded {tasks} pick+pour tasks (144x256 overview every frame) in {seconds:.1f} s "
        f"with the default workers: {3600 * tasks / seconds:.0f} tasks/hour"
    )


if __name__ == "__main__":
    main()
