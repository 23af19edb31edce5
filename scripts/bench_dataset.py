"""Benchmark: recorder frames/s, and the fast windowed loader against stock LeRobot access.

Runs everything in one process on the same data and prints ratios against the stock baseline:

    .venv/bin/python scripts/bench_dataset.py [--episodes 8] [--stock-samples 400]
    .venv/bin/python scripts/bench_dataset.py --smoke   # 2 episodes, 10 stock samples, 1 epoch: seconds
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from mmhub.collect import episode_seed  # noqa: E402
from mmhub.datasets import FrameTable, WindowedDataset, iterate_batches, open_lerobot  # noqa: E402
from mmhub.datasets.recorder import DatasetRecorder  # noqa: E402
from mmhub.registry import SUITES  # noqa: E402
from mmhub.suite import Episode  # noqa: E402

PAST, FUTURE = range(-5, 1), range(0, 20)  # DPM-like windows: 5 past frames, 20 future ones
EPOCHS = 5  # timed epochs of the fast loader
SMOKE = {"episodes": 2, "stock_samples": 10, "epochs": 1}


def record(root: Path, schema, episodes: list[Episode]) -> tuple[float, int]:
    recorder = DatasetRecorder(root, schema)
    frames = sum(len(e.frames) for e in episodes)
    start = time.perf_counter()
    for episode in episodes:
        recorder.append(episode)
    return frames / (time.perf_counter() - start), frames


def stock_rate(root: Path, windows: dict, fps: int, samples: int) -> float:
    dataset = open_lerobot(root, delta_timestamps={k: [i / fps for i in v] for k, v in windows.items()})
    rows = np.random.default_rng(0).integers(0, len(dataset), samples)
    start = time.perf_counter()
    for i in rows:
        dataset[int(i)]
    return samples / (time.perf_counter() - start)


def fast_rate(root: Path, windows: dict, epochs: int = EPOCHS) -> tuple[float, float]:
    start = time.perf_counter()
    data = WindowedDataset(FrameTable(root, keys=list(windows)), windows)
    for _batch in iterate_batches(data, 256, shuffle=False, seed=0):  # first epoch decodes video once
        pass
    warm = time.perf_counter() - start
    start = time.perf_counter()
    for epoch in range(epochs):
        for _batch in iterate_batches(data, 256, shuffle=True, seed=epoch):
            pass
    return epochs * len(data) / (time.perf_counter() - start), warm


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--stock-samples", type=int, default=400)
    parser.add_argument("--smoke", action="store_true", help="the same measurements on tiny counts")
    args = parser.parse_args()
    args.epochs = EPOCHS
    if args.smoke:
        vars(args).update(SMOKE)
    suite = SUITES.get("mountaincar")()
    print(f"simulating {args.episodes} mountaincar episodes ...")
    episodes = [suite.record_episode(episode_seed(0, i)) for i in range(args.episodes)]
    image_key = "observation.images.overview"
    # a suite of its own name: checked as plain LeRobot, not against mountaincar's schema with its video
    lowdim_schema = replace(
        suite.schema,
        suite=f"{suite.schema.suite}-lowdim",
        features=tuple(f for f in suite.schema.features if not f.is_visual),
    )
    lowdim_episodes = [
        Episode([{k: v for k, v in f.items() if k != image_key} for f in e.frames], e.metadata)
        for e in episodes
    ]
    torch.set_num_threads(1)  # the stock path is single-threaded per sample; compare like with like
    with tempfile.TemporaryDirectory() as tmp:
        video_root, lowdim_root = Path(tmp) / "video", Path(tmp) / "lowdim"
        video_fps, frames = record(video_root, suite.schema, episodes)
        lowdim_fps, _ = record(lowdim_root, lowdim_schema, lowdim_episodes)
        print(
            f"recorder: {video_fps:8.1f} frames/s with a 96x144 AV1 video feature, "
            f"{lowdim_fps:8.1f} frames/s low-dimensional only ({frames} frames, {args.episodes} episodes)"
        )
        lowdim_windows = {"observation.state": PAST, "action": FUTURE}
        video_windows = {**lowdim_windows, image_key: [0]}
        for name, root, windows in (
            ("low-dimensional windows", lowdim_root, lowdim_windows),
            ("windows + video frame", video_root, video_windows),
        ):
            stock = stock_rate(root, windows, suite.schema.fps, args.stock_samples)
            fast, warm = fast_rate(root, windows, args.epochs)
            print(
                f"{name:24s} stock LeRobot {stock:9.1f} samples/s | fast loader {fast:11.1f} samples/s "
                f"(first epoch incl. decoding {warm:.2f} s) | ratio {fast / stock:8.1f}x"
            )


if __name__ == "__main__":
    main()
