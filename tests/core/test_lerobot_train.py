"""LeRobot's own `lerobot-train` trains its ACT policy on an mmhub dataset and saves a checkpoint.

ACT runs with its defaults where they matter (VAE on, action chunks, batch > 1) and a small
transformer. mountaincar's action is a one-hot of 3, not a scalar: LeRobot 0.4.4 writes every
shape-(1,) feature as a scalar parquet column, and ACT then fails on a 1-D action ("mat1 and mat2
shapes cannot be multiplied", lerobot/policies/act/modeling_act.py:413).
"""

import os
import re
import subprocess
import sys
import time

import pytest

STEPS = 3


def lerobot_train_args(dataset_root, output_dir) -> list[str]:
    return [
        "--dataset.repo_id=local/ds",
        f"--dataset.root={dataset_root}",
        "--dataset.video_backend=pyav",
        "--policy.type=act",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--policy.pretrained_backbone_weights=null",  # no ImageNet download
        "--policy.chunk_size=10",
        "--policy.n_action_steps=10",
        # a small transformer: the ResNet18 backbone is still the bulk of the 11M parameters
        "--policy.dim_model=64",
        "--policy.n_heads=2",
        "--policy.dim_feedforward=128",
        "--policy.n_encoder_layers=1",
        f"--steps={STEPS}",
        "--batch_size=2",
        "--num_workers=0",
        "--log_freq=1",
        "--eval_freq=0",
        f"--output_dir={output_dir}",
        "--wandb.enable=false",
    ]


def run_lerobot_train(args: list[str], cwd) -> subprocess.CompletedProcess:
    """`lerobot-train` with `args`, offline, its output (stdout and stderr) in `.stdout`."""
    return subprocess.run(
        [sys.executable, "-m", "lerobot.scripts.lerobot_train", *args],
        cwd=cwd,
        env={**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled"},
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=600,
    )


@pytest.mark.slow
def test_lerobot_train_act_on_mountaincar(tmp_path):
    from mmhub.collect import collect

    dataset_root = collect("mountaincar", 3, tmp_path / "ds", workers=1, progress=False)
    output_dir = tmp_path / "train"  # lerobot-train refuses an existing output dir

    start = time.monotonic()
    result = run_lerobot_train(lerobot_train_args(dataset_root, output_dir), tmp_path)
    elapsed = time.monotonic() - start
    log = result.stdout
    print(f"lerobot-train took {elapsed:.1f}s")
    assert result.returncode == 0, log[-4000:]

    losses = [float(v) for v in re.findall(r"\bstep:\d+ .*?\bloss:([-+\d.e]+)", log)]
    assert len(losses) == STEPS, log[-4000:]
    assert all(loss == loss and loss < float("inf") for loss in losses), losses
    print("losses", losses)

    checkpoint = output_dir / "checkpoints" / f"{STEPS:06d}" / "pretrained_model"
    assert (checkpoint / "model.safetensors").is_file(), sorted(output_dir.rglob("*"))
    assert (checkpoint / "config.json").is_file()
    assert (output_dir / "checkpoints" / "last").exists()
