import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import file_bytes

from mmhub.collect import collect
from mmhub.datasets import FrameTable
from mmhub.datasets.recorder import read_episode_info
from mmhub.datasets.validation import validate_dataset


def test_stock_lerobot_opens_it_in_a_separate_process(mountaincar_dataset):
    script = textwrap.dedent(f"""
        import torch
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
        ds = LeRobotDataset("local/ds", root={str(mountaincar_dataset)!r}, video_backend="pyav")
        frame = ds[3]
        assert isinstance(frame["task"], str) and frame["task"].startswith("the ")
        assert frame["observation.images.overview"].shape == (3, 96, 144)
        loader = torch.utils.data.DataLoader(ds, batch_size=16, shuffle=True, num_workers=0)
        batch = next(iter(loader))
        assert batch["observation.state"].shape == (16, 2) and len(batch["task"]) == 16
        print("frames", ds.num_frames, "episodes", ds.num_episodes)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "episodes 4" in out.stdout


def test_expert_episodes_are_labelled_by_their_thresholds(mountaincar_dataset):
    info = read_episode_info(mountaincar_dataset)
    assert [e["episode_index"] for e in info] == [0, 1, 2, 3]
    table = FrameTable(mountaincar_dataset)
    for e in info:
        positions = table.columns["observation.state"][list(table.episode_frames(e["episode_index"])), 0]
        if e["behaviour"] == "top":
            assert e["max_amplitude"] > 1.0
        else:
            assert float(positions.max()) < 0.5
        assert e["suite"] == "mountaincar" and isinstance(e["seed"], int)


def _episodes_done(root: Path) -> int:
    path = root / "meta" / "mmhub_episodes.jsonl"
    return len(path.read_text().splitlines()) if path.exists() else 0


def test_kill_mid_recording_keeps_finished_episodes_and_resume_completes(mountaincar_dataset, tmp_path):
    root = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "mmhub.cli",
        "collect",
        "mountaincar",
        "--episodes",
        "4",
        "--root",
        str(root),
        "--workers",
        "1",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 240
    while _episodes_done(root) < 2 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(0.1)  # into the next episode's simulation, before its write begins
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = _episodes_done(root)
    assert 2 <= done < 4, f"the kill should land mid-recording, {done} episodes were done"
    assert validate_dataset(root) == []
    before = FrameTable(root)
    kept = {k: before.columns[k].clone() for k in ("observation.state", "action")}
    seeds = [e["seed"] for e in read_episode_info(root)]

    collect("mountaincar", 4, root, resume=True, workers=1, progress=False)
    assert validate_dataset(root) == []
    after = FrameTable(root)
    assert after.num_episodes == 4
    n = before.num_frames
    for key, values in kept.items():  # finished episodes are untouched
        np.testing.assert_array_equal(after.columns[key][:n].numpy(), values.numpy())
    assert [e["seed"] for e in read_episode_info(root)][:done] == seeds
    uninterrupted = mountaincar_dataset  # the same 4 episodes (seed 0), collected in one go
    assert [e["seed"] for e in read_episode_info(uninterrupted)] == [
        e["seed"] for e in read_episode_info(root)
    ]
    np.testing.assert_array_equal(
        FrameTable(uninterrupted).columns["observation.state"].numpy(),
        after.columns["observation.state"].numpy(),
    )
    assert json.loads((root / "meta" / "info.json").read_text())["total_episodes"] == 4


@pytest.mark.slow
def test_a_collection_on_a_local_ray_cluster_equals_a_local_one_bit_for_bit(mountaincar_dataset, tmp_path):
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)  # the cluster the collection joins
    try:
        root = collect("mountaincar", 4, tmp_path / "ds", workers=2, executor="ray", progress=False)
        assert ray.is_initialized()  # it joined this cluster and left it running
    finally:
        ray.shutdown()
    assert mountaincar_dataset.name == root.name and file_bytes(root) == file_bytes(mountaincar_dataset)


def test_address_without_ray_is_refused_and_writes_nothing(tmp_path, capsys):
    from mmhub.cli import main

    root = tmp_path / "ds"
    args = ["collect", "mountaincar", "--episodes", "1", "--root", str(root), "--address", "auto"]
    assert main(args) == 2
    assert "--executor ray" in capsys.readouterr().err and not root.exists()
