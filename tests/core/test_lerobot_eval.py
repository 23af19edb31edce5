"""`mmhub eval` rolls out a policy trained by LeRobot's own `lerobot-train` (ACT on a tabletop
dataset, image + state) in the tabletop suite, through `LeRobotPolicy`."""

import json

import numpy as np
import pytest
from test_lerobot_train import lerobot_train_args, run_lerobot_train  # the ACT command of README.md

from mmhub.errors import CheckpointError, ConfigError
from mmhub.lerobot_policy import lerobot_pretrained_dir
from mmhub.policy import load_policy

# image + state only: ACT's default inputs would add observation.environment_state, the object poses
IMAGE_AND_STATE = {
    "observation.state": {"type": "STATE", "shape": [7]},
    "observation.images.overview": {"type": "VISUAL", "shape": [3, 144, 256]},
}


def test_a_folder_that_is_no_policy_is_refused_and_lerobot_folders_are_found(tmp_path):
    with pytest.raises(CheckpointError, match="neither an mmhub policy or run nor a LeRobot"):
        load_policy(tmp_path)
    pretrained = tmp_path / "checkpoints" / "last" / "pretrained_model"
    pretrained.mkdir(parents=True)
    (pretrained / "config.json").write_text("{}")
    assert lerobot_pretrained_dir(tmp_path) is None  # an mmhub-like config.json alone is not LeRobot's
    (pretrained / "policy_preprocessor.json").write_text("{}")
    for folder in (tmp_path, pretrained.parent, pretrained):  # output dir, checkpoint step, model
        assert lerobot_pretrained_dir(folder) == pretrained


@pytest.mark.slow
def test_an_act_trained_by_lerobot_train_acts_in_tabletop_through_mmhub_eval(recorded, tmp_path, monkeypatch):
    from mmhub.cli import main
    from mmhub.evaluation import rollout
    from mmhub.registry import SUITES

    output_dir = tmp_path / "train"
    args = lerobot_train_args(recorded("tabletop", 2), output_dir)
    args.append(f"--policy.input_features={json.dumps(IMAGE_AND_STATE)}")
    result = run_lerobot_train(args, tmp_path)
    assert result.returncode == 0, result.stdout[-4000:]

    policy = load_policy(output_dir)
    assert policy.name == "lerobot-act"
    assert policy.config.input_features == list(IMAGE_AND_STATE)  # so the env renders the camera
    suite = SUITES.get("tabletop")()
    env = suite.make_env(render=True, subtask="pick")
    observation = env.reset(seed=1_000_000)
    policy.reset()
    action = policy.select_action(observation)
    env.close()
    assert action.shape == suite.schema["action"].shape and np.isfinite(action).all()
    queue = policy.lerobot._action_queue
    assert len(queue) == policy.lerobot.config.n_action_steps - 1  # the rest of the chunk
    policy.reset()
    assert len(policy.lerobot._action_queue) == 0

    steps = 12  # more than one chunk of 10
    (run,) = rollout(policy, "tabletop", 1, max_steps=steps, progress=False, subtask="pick")
    assert run.length == steps and np.isfinite(run.states).all()

    # `--set` changes LeRobot's config for one load; a field it lacks is refused by name
    assert load_policy(output_dir, {"n_action_steps": "5"}).lerobot._action_queue.maxlen == 5
    with pytest.raises(ConfigError, match="no field \\['nope'\\]"):
        load_policy(output_dir, {"nope": "1"})

    # the whole command, on a short episode
    monkeypatch.setattr(type(suite), "max_steps", steps)
    out = tmp_path / "eval"
    command = ["eval", str(output_dir), "--env", "tabletop", "--episodes", "1", "--option", "subtask=pick"]
    assert main([*command, "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["family"] == "lerobot-act" and metrics["rollouts"][0]["length"] == steps
