"""Reward-model throughput: rewards per second when scoring 1,000 (trajectory, sentence) pairs on this
CPU, batched (`RewardPolicy.score`) against the same pairs one at a time (the baseline, same
process), and a trained run's time to its best validation loss.

    .venv/bin/python scripts/bench_reward.py --run outputs/reward/runs/full
    .venv/bin/python scripts/bench_reward.py --smoke     # an untrained model on synthetic trajectories
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from mmhub.envs.mountaincar.suite import MAX_STEPS, TEMPLATES
from mmhub.policies.reward.configuration_reward import RewardConfig
from mmhub.policies.reward.modeling_reward import RewardPolicy

from mmhub.language import describe
from mmhub.policy import load_policy
from mmhub.runs import read_metrics, run_seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", type=Path, help="a trained reward run (default: an untrained model)")
    parser.add_argument("--pairs", type=int, default=1000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--smoke", action="store_true", help="20 pairs")
    args = parser.parse_args()
    if args.smoke:
        args.pairs = 20
    torch.set_num_threads(args.threads)
    policy = load_policy(args.run) if args.run else untrained()
    print(
        f"model: {args.run or 'untrained'}; {args.pairs} pairs of 80-{MAX_STEPS}-step trajectories; "
        f"{args.threads} thread(s)"
    )
    rng = np.random.default_rng(0)
    trajectories = [synthetic_trajectory(rng) for _ in range(args.pairs)]
    sentences = [describe(TEMPLATES[["bottom", "middle", "top"][i % 3]], rng) for i in range(args.pairs)]
    for s in set(sentences):  # the sentence encoder's cache: warm, as in training and RL
        policy.sentences(s)

    started = time.perf_counter()
    single = [policy.score([t], [s])[0] for t, s in zip(trajectories, sentences, strict=True)]
    baseline = time.perf_counter() - started
    started = time.perf_counter()
    batched = policy.score(trajectories, sentences, batch_size=args.batch_size)
    elapsed = time.perf_counter() - started
    assert np.allclose(batched, single, atol=1e-4), "batched and single scores differ"
    print(f"one at a time (baseline): {args.pairs / baseline:.0f} rewards/s")
    print(
        f"batched ({args.batch_size} a batch): {args.pairs / elapsed:.0f} rewards/s "
        f"({baseline / elapsed:.1f}x)"
    )
    if args.run:
        convergence(args.run)


def untrained() -> RewardPolicy:
    shapes = {"observation.state": [2], "action": [3], "annotation.behaviour": [1]}
    stats = {
        "observation.state": {"min": np.array([-1.2, -0.07]), "max": np.array([0.6, 0.07])},
        "action": {"min": np.zeros(3), "max": np.ones(3)},
    }
    torch.manual_seed(0)
    return RewardPolicy(RewardConfig(feature_shapes=shapes), stats=stats).eval()


def synthetic_trajectory(rng: np.random.Generator) -> dict[str, np.ndarray]:
    steps = int(rng.integers(80, MAX_STEPS + 1))
    position = -0.52 + np.cumsum(rng.normal(0, 0.02, steps))
    velocity = np.gradient(position)
    return {
        "observation.state": np.stack([position, velocity], 1),
        "action": np.eye(3)[rng.integers(0, 3, steps)],
    }


def convergence(run: Path) -> None:
    """Wall time from the run's start to the metrics record of its best validation loss."""
    records = read_metrics(run)
    val = [r for r in records if r.get("split") == "val"]
    best = min(val, key=lambda r: r["loss"])
    total = run_seconds(run)
    per_step = total / records[-1]["step"]
    print(
        f"training: best validation loss {best['loss']:.4f} at step {best['step']} of {records[-1]['step']}, "
        f"about {best['step'] * per_step / 60:.1f} min into a {total / 60:.1f} min run"
    )


if __name__ == "__main__":
    main()
