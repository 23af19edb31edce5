"""How long the DPM takes per control step, against the slip simulation's own step in this process.

    python scripts/bench_dpm.py --run outputs/slip/dpm          # a trained run
    python scripts/bench_dpm.py                                  # an untrained model of the same size
    python scripts/bench_dpm.py --smoke                          # the same calls, a few repeats each

Prints milliseconds per call and ratios: deterministic control step vs the 10 ms budget of the
100 Hz loop and vs one simulation step; 500 Monte Carlo dropout passes batched vs one at a time;
one frame of the slip suite's `grasp_camera` view vs the simulation step (what recording it at
every frame costs a collection, which is why the option is off by default).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

BUDGET_MS = 10.0  # one control step at 100 Hz
MC_SAMPLES = 500  # Monte Carlo dropout passes per prediction
REPEATS = {"batched": 20, "sequential": 3}  # timed calls of the two Monte Carlo variants
SMOKE_STEPS = 10


def _timed(fn, repeats: int) -> float:
    fn()  # warm-up
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats * 1000


def main() -> None:
    from mmhub.envs import make_env
    from mmhub.envs.slip.env import SlipEnv
    from mmhub.envs.slip.suite import GRASP_CAMERA_SIZE

    from mmhub.policy import load_policy
    from mmhub.registry import POLICIES

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--run", default=None, help="trained dpm run (default: an untrained model)")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the control loop uses 1)")
    parser.add_argument("--smoke", action="store_true", help=f"{SMOKE_STEPS} steps and one repeat per timing")
    args = parser.parse_args()
    repeats = dict.fromkeys(REPEATS, 1) if args.smoke else REPEATS
    if args.smoke:
        args.steps = SMOKE_STEPS
    torch.set_num_threads(args.threads)
    if args.run:
        policy = load_policy(args.run)
    else:
        config = POLICIES.get("dpm").config_class(
            feature_shapes={"observation.tactile": [58], "annotation.object_angle": [1]}
        )
        policy = POLICIES.get("dpm")(config).eval()
    env = make_env("slip", object=2)
    observations = [env.reset(0)]
    action = np.array([env.loosened_command])
    start = time.perf_counter()
    for _ in range(args.steps):
        observations.append(env.step(action).observation)
    sim_ms = (time.perf_counter() - start) / args.steps * 1000
    env.close()
    camera_env = SlipEnv(object=2, grasp_camera=True)  # as a grasp_camera collection records
    camera_env.reset(0)
    frame_ms = _timed(lambda: camera_env.world.render("grasp"), args.steps)
    camera_env.close()

    policy.reset()
    calls = iter(observations * 3)
    control_ms = _timed(lambda: policy.select_action(next(calls)), args.steps)
    window = {"observation.tactile": np.stack([o["observation.tactile"] for o in observations[-6:]])}
    batched_ms = _timed(lambda: policy.predict(window, samples=MC_SAMPLES), repeats["batched"])
    sequential_ms = _timed(
        lambda: [policy.predict(window, samples=2) for _ in range(MC_SAMPLES // 2)], repeats["sequential"]
    )
    print(f"torch threads: {args.threads}; model: {'trained ' + args.run if args.run else 'untrained'}")
    print(f"slip simulation step (baseline): {sim_ms:.2f} ms (1.00x)")
    height, width = GRASP_CAMERA_SIZE
    print(
        f"grasp_camera frame ({height}x{width}, rendered every 100 Hz step when recorded): "
        f"{frame_ms:.2f} ms = {frame_ms / sim_ms:.2f}x the simulation step"
    )
    print(
        f"DPM control step (window update + deterministic pass + controller): {control_ms:.3f} ms "
        f"= {control_ms / sim_ms:.3f}x the simulation step, {control_ms / BUDGET_MS:.3f}x the 10 ms budget"
    )
    print(
        f"{MC_SAMPLES} Monte Carlo dropout passes: batched {batched_ms:.1f} ms "
        f"vs {MC_SAMPLES // 2} calls of 2 {sequential_ms:.1f} ms "
        f"({sequential_ms / batched_ms:.1f}x slower unbatched)"
    )


if __name__ == "__main__":
    main()
