"""Captioner cost on this CPU: one description by beam search (width 5) and 500 Monte Carlo dropout
passes in one batch, each against greedy decoding of the same episode in the same process (the
baseline), median of `--repeats`; and a trained run's training time.

    .venv/bin/python scripts/bench_captioner.py --run outputs/captioner/runs/both
    .venv/bin/python scripts/bench_captioner.py --smoke     # an untrained model on a synthetic episode
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from mmhub.policies.captioner.configuration_captioner import IMAGE, JOINTS, OBJECTS, CaptionerConfig
from mmhub.policies.captioner.modeling_captioner import CaptionerPolicy

from mmhub.datasets.loading import FrameTable
from mmhub.policy import load_policy
from mmhub.runs import read_run_info, run_seconds

IMAGE_HW = (144, 256)  # the describe suite's overview camera


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", type=Path, help="a trained captioner run (default: an untrained model)")
    parser.add_argument("--samples", type=int, default=500, help="Monte Carlo passes")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--smoke", action="store_true", help="an untrained model, 2 repeats")
    args = parser.parse_args()
    if args.smoke:
        args.run, args.repeats, args.samples = None, 2, 50
    torch.set_num_threads(args.threads)
    policy = (
        load_policy(args.run)
        if args.run
        else CaptionerPolicy(CaptionerConfig(feature_shapes={IMAGE: [3, *IMAGE_HW]}))
    )
    observation = held_out_episode(policy, args.run) if args.run else synthetic_episode()
    print(f"model: {args.run or 'untrained'} ({policy.config.architecture}, inputs={policy.config.inputs}); "
          f"{args.threads} thread(s); median of {args.repeats}")  # fmt: skip

    def median_ms(call) -> float:
        call()  # warm-up
        times = []
        for _ in range(args.repeats):
            started = time.perf_counter()
            call()
            times.append(1000 * (time.perf_counter() - started))
        return statistics.median(times)

    greedy = median_ms(lambda: policy.describe(observation, beam=False))
    beam = median_ms(lambda: policy.describe(observation, beam=True))
    monte_carlo = median_ms(lambda: policy.predict(observation, samples=args.samples))
    print(f"greedy decoding (baseline): {greedy:.1f} ms")
    print(f"beam search, width {policy.config.beam_width}: {beam:.1f} ms ({beam / greedy:.2f}x greedy)")
    ratio = monte_carlo / greedy
    print(f"{args.samples} Monte Carlo passes, one batch: {monte_carlo:.1f} ms ({ratio:.2f}x greedy)")
    print(f"sentence: {policy.describe(observation)!r}")
    if args.run:
        info = read_run_info(args.run)
        print(f"training: {run_seconds(args.run) / 60:.1f} min for {policy.config.steps} steps "
              f"on {len(info['splits']['train'])} training episodes")  # fmt: skip


def held_out_episode(policy, run: Path) -> dict:
    """The first test episode of the run's own split, as `predict` takes it."""
    info = read_run_info(run)
    table = FrameTable(info["dataset"], keys=[JOINTS, OBJECTS])
    episode = info["splits"]["test"][0]
    frames = table.episode_frames(episode)
    return {
        JOINTS: table.episode_values(JOINTS, episode).numpy(),
        IMAGE: table.episode_images(IMAGE, episode, [0, -1]).numpy(),
        OBJECTS: table.columns[OBJECTS][[frames.start, frames.stop - 1]].numpy(),
    }


def synthetic_episode() -> dict:
    rng = np.random.default_rng(0)
    objects = np.zeros((2, 25), np.float32)
    objects[:, :5] = (2, 0.3, 0.3, 0.5, 0.45)
    return {
        JOINTS: rng.normal(size=(240, 14)).astype(np.float32),
        IMAGE: rng.integers(0, 256, (2, *IMAGE_HW, 3), dtype=np.uint8),
        OBJECTS: objects,
    }


if __name__ == "__main__":
    main()
