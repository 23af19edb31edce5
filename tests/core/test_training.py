import json

import pytest

from mmhub.evaluation import evaluate
from mmhub.policy import load_policy
from mmhub.runs import latest_checkpoint, read_metrics
from mmhub.training import train


def test_train_resume_and_evaluate(mountaincar_dataset, tmp_path):
    run = tmp_path / "run"
    train(
        "bc",
        mountaincar_dataset,
        run,
        overrides={"steps": "40", "eval_every": "20", "batch_size": "64"},
        progress=False,
    )
    assert latest_checkpoint(run).name == "step-00000040"
    splits = json.loads((run / "run.json").read_text())["splits"]
    assert sorted(sum(splits.values(), [])) == [0, 1, 2, 3]
    with pytest.raises(FileExistsError, match="already holds a run"):
        train("bc", mountaincar_dataset, run, progress=False)

    config = json.loads((latest_checkpoint(run) / "config.json").read_text())
    config["steps"] = 60
    (latest_checkpoint(run) / "config.json").write_text(json.dumps(config))
    train("bc", mountaincar_dataset, run, resume=True, progress=False)
    steps = [r["step"] for r in read_metrics(run) if r["split"] == "val"]
    assert steps == [20, 40, 60]
    best = min(r["loss"] for r in read_metrics(run) if r["split"] == "val")
    assert load_policy(run).config.feature_shapes == {"observation.state": [2], "action": [3]}

    report = evaluate(
        run, tmp_path / "eval", dataset=mountaincar_dataset, env="mountaincar", episodes=2, progress=False
    )
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert 0.0 <= metrics["success_rate"] <= 1.0 and len(metrics["rollouts"]) == 2
    assert metrics["offline"]["episodes"] == splits["test"]
    assert metrics["offline"]["loss"] >= 0 and best > 0
    text = report.read_text()
    assert "<table>" in text and "rollouts.png" in text and (tmp_path / "eval" / "loss_curve.png").exists()
    assert "success rate" in (tmp_path / "eval" / "report.md").read_text()


def test_train_on_a_metadata_subset(mountaincar_dataset, tmp_path):
    train(
        "bc",
        mountaincar_dataset,
        tmp_path / "top",
        overrides={"steps": "2", "eval_every": "2"},
        where={"behaviour": "top"},
        progress=False,
    )
    chosen = sum(json.loads((tmp_path / "top" / "run.json").read_text())["splits"].values(), [])
    from mmhub.datasets.recorder import read_episode_info

    assert {read_episode_info(mountaincar_dataset)[i]["behaviour"] for i in chosen} == {"top"}
    with pytest.raises(ValueError, match="no episode"):
        train("bc", mountaincar_dataset, tmp_path / "none", where={"behaviour": "flying"}, progress=False)


def test_a_where_value_may_list_alternatives(mountaincar_dataset):
    from mmhub.datasets.loading import select_episodes
    from mmhub.datasets.recorder import read_episode_info

    behaviour = {e["episode_index"]: e["behaviour"] for e in read_episode_info(mountaincar_dataset)}
    either = select_episodes(mountaincar_dataset, {"behaviour": "top,bottom"})
    assert either and {behaviour[i] for i in either} <= {"top", "bottom"}
    assert sorted(either) == sorted(
        select_episodes(mountaincar_dataset, {"behaviour": "top"})
        + select_episodes(mountaincar_dataset, {"behaviour": "bottom"})
    )


def test_a_suites_defaults_start_a_new_run_and_the_command_line_wins(
    mountaincar_dataset, tmp_path, monkeypatch
):
    from mmhub.policies.bc.configuration_bc import BCConfig

    monkeypatch.setattr(BCConfig, "suite_defaults", {"mountaincar": {"steps": "2", "eval_every": "1"}})
    train("bc", mountaincar_dataset, tmp_path / "suite", progress=False)
    assert load_policy(tmp_path / "suite").config.steps == 2
    train("bc", mountaincar_dataset, tmp_path / "mine", overrides={"steps": "3"}, progress=False)
    config = load_policy(tmp_path / "mine").config
    assert (config.steps, config.eval_every) == (3, 1)


def test_a_cosine_schedule_falls_from_lr_to_zero_and_constant_stays():
    from mmhub.policies.bc.configuration_bc import BCConfig

    from mmhub.errors import ConfigError
    from mmhub.training import learning_rate

    cosine = BCConfig(steps=100, lr=0.01, lr_schedule="cosine")
    assert [round(learning_rate(cosine, s), 6) for s in (0, 50, 100)] == [0.01, 0.005, 0.0]
    assert learning_rate(cosine, 25) > learning_rate(cosine, 26)
    assert learning_rate(BCConfig(steps=100, lr=0.01), 70) == 0.01
    with pytest.raises(ConfigError, match="lr_schedule"):
        BCConfig(lr_schedule="linear")


@pytest.mark.slow
def test_two_process_accelerate_training_matches_one_process_and_resumes(mountaincar_dataset, tmp_path):
    """`accelerate launch` with two ranks (gloo on this machine's CPUs): rank 0 alone writes the
    metrics, checkpoints and policy; each rank trains on half of every batch, so the loss curve is
    the one-process curve up to dropout masks and summation order (stated tolerance: 5%)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    steps = ["--set", "steps=20", "--set", "eval_every=10"]
    train(
        "bc",
        mountaincar_dataset,
        tmp_path / "one",
        overrides={"steps": "20", "eval_every": "10"},
        progress=False,
    )
    launch = [
        str(Path(sys.executable).parent / "accelerate"), "launch", "--multi_gpu", "--num_processes", "2",
        "--num_machines", "1", "--mixed_precision", "no", "--dynamo_backend", "no", "-m", "mmhub.cli",
    ]  # fmt: skip
    run = tmp_path / "two"
    args = ["train", "bc", "--dataset", str(mountaincar_dataset), "--out", str(run)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run([*launch, *args, *steps], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count("policy written to") == 1  # rank 0 reports for both
    one, two = read_metrics(tmp_path / "one"), read_metrics(run)
    assert [(r["step"], r["split"]) for r in two] == [(r["step"], r["split"]) for r in one]  # written once
    for a, b in zip(one, two, strict=True):
        assert b["loss"] == pytest.approx(a["loss"], rel=0.05), (a, b)
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == [
        "latest",
        "step-00000010",
        "step-00000020",
    ]
    load_policy(run)
    more = ["--set", "steps=30", "--set", "eval_every=10", "--resume"]
    done = subprocess.run([*launch, *args, *more], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert [r["step"] for r in read_metrics(run)] == [10, 10, 20, 20, 30, 30]
    assert latest_checkpoint(run).name == "step-00000030"
