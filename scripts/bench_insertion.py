"""Benchmark: dual-UR5e step rate per controller and rendering mode, and the cost of recording.

Everything runs in one process on this machine, and rates are printed against a baseline from the
same run (bare joint-position env.step):

    .venv/bin/python scripts/bench_insertion.py [--steps 200] [--episodes 2]
    .venv/bin/python scripts/bench_insertion.py --smoke   # 2 steps, 1 (shorter) kinesthetic episode

1. control steps/s of the insertion world holding still: robosuite's OSC_POSE vs JOINT_POSITION,
   each without cameras, with the suite's three cameras as recorded (collision geoms, no
   reflections), and with visual meshes;
2. an expert episode: bare env.step, the same with camera frames (what `record_episode` does),
   and recorded into a LeRobot dataset (frames validated, video encoded, episode saved).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")
os.environ.setdefault("MUJOCO_GL", "egl")  # mujoco picks its GL backend when first imported

import numpy as np  # noqa: E402
from mmhub.envs import get_suite  # noqa: E402
from mmhub.envs.insertion.env import InsertionEnv, run_demonstration  # noqa: E402
from mmhub.envs.insertion.suite import CAMERA_SIZES  # noqa: E402
from mmhub.envs.insertion.world import InsertionWorld  # noqa: E402
from robosuite.controllers import load_composite_controller_config  # noqa: E402

from mmhub.collect import episode_seed  # noqa: E402
from mmhub.datasets.recorder import DatasetRecorder  # noqa: E402

MODALITY = "teleop"  # the expert whose episodes are timed
SMOKE = {"steps": 2, "episodes": 1, "modality": "kinesthetic"}  # kinesthetic demos are the shortest


def hold_rate(controller: str, cameras: dict | None, visual: bool, steps: int) -> float:
    config = (
        load_composite_controller_config(controller="BASIC", robot="UR5e") if controller == "osc" else None
    )
    world = InsertionWorld(cameras=cameras, controller_config=config, visual_meshes=visual)
    try:
        world.start(0)
        # OSC takes pose deltas (zeros hold still); joint control takes the joints to hold
        joints = np.zeros(12) if controller == "osc" else world.start_joints
        grippers = np.ones(2)
        world.act(joints, grippers)
        start = time.perf_counter()
        for _ in range(steps):
            world.act(joints, grippers)
            if cameras:
                world.images()
        return steps / (time.perf_counter() - start)
    finally:
        world.close()


def episode_rates(seeds: list[int], modality: str = MODALITY) -> dict[str, float]:
    rates = {}
    for label, render in (("bare env.step", False), ("env.step + 3 camera frames", True)):
        env = InsertionEnv(render=render)
        steps, start = 0, time.perf_counter()
        try:
            for seed in seeds:
                observations, _, _ = run_demonstration(env, modality, seed)
                steps += len(observations)
        finally:
            env.close()
        rates[label] = steps / (time.perf_counter() - start)
    suite = get_suite("insertion")
    with tempfile.TemporaryDirectory() as tmp:
        recorder = DatasetRecorder(Path(tmp) / "ins", suite.schema)
        steps, start = 0, time.perf_counter()
        for seed in seeds:
            episode = suite.record_episode(seed, modality=modality)
            recorder.append(episode)
            steps += len(episode.frames)
        rates["recorded into a LeRobot dataset"] = steps / (time.perf_counter() - start)
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="control steps per hold measurement")
    parser.add_argument("--episodes", type=int, default=2, help="teleop episodes per recording measurement")
    parser.add_argument("--smoke", action="store_true", help="the same measurements on tiny counts")
    args = parser.parse_args()
    args.modality = MODALITY
    if args.smoke:
        vars(args).update(SMOKE)
    print("1. insertion world holding still (20 Hz control, 25 physics steps per control step)")
    rows = []
    for controller in ("joint", "osc"):
        for label, cameras, visual in (
            ("no cameras", None, False),
            ("3 cameras, collision geoms", CAMERA_SIZES, False),
            ("3 cameras, visual meshes", CAMERA_SIZES, True),
        ):
            rows.append((controller, label, hold_rate(controller, cameras, visual, args.steps)))
    baseline = rows[0][2]
    for controller, label, rate in rows:
        print(f"   {controller:5s} {label:28s} {rate:7.1f} steps/s  ({rate / baseline:5.2f}x bare joint)")
    print(f"2. {args.modality} expert episodes ({args.episodes}), cameras {CAMERA_SIZES}")
    rates = episode_rates([episode_seed(0, i) for i in range(args.episodes)], args.modality)
    bare = rates["bare env.step"]
    for label, rate in rates.items():
        print(f"   {label:34s} {rate:7.1f} steps/s  ({rate / bare:5.2f}x bare env.step)")


if __name__ == "__main__":
    main()
