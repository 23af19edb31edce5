import re

import numpy as np
import pytest
from mmhub.envs import make_env
from mmhub.envs.mountaincar.env import ScriptedDriver, classify
from mmhub.envs.mountaincar.suite import TEMPLATES, VALLEY

from mmhub.suite import OptionError

PUSH_RIGHT = np.array([0.0, 0.0, 1.0], dtype=np.float32)


def drive(env, seed: int, pump: bool) -> bool:
    obs = env.reset(seed)
    for _ in range(200):
        velocity = obs["observation.state"][1]
        action = (PUSH_RIGHT if velocity >= 0 else PUSH_RIGHT[::-1].copy()) if pump else np.eye(3)[1]
        result = env.step(action.astype(np.float32))
        obs = result.observation
        if result.done:
            break
    return env.success()


def test_rollouts_are_asked_for_a_behaviour_and_judged_by_its_class():
    top, bottom = make_env("mountaincar"), make_env("mountaincar", behaviour="bottom")
    try:
        assert drive(top, 0, pump=True) and not drive(bottom, 0, pump=True)  # pumping reaches the top
        assert not drive(top, 0, pump=False)
        first = top.reset(5)["task"]
        assert first == top.reset(5)["task"]  # the instruction is the seed's, drawn from its own stream
        words = {w for template in TEMPLATES["top"] for w in re.split(r"[{}|\s,]+", template) if w}
        assert set(re.split(r"[\s,]+", first)) <= words  # a "top" sentence, as the default asks
    finally:
        top.close()
        bottom.close()


def test_classes_follow_the_research_thresholds():
    assert classify(np.array([-0.5, 0.2, 0.55])) == "top"
    assert classify(np.array([VALLEY, VALLEY + 0.3])) == "middle"
    assert classify(np.array([VALLEY, VALLEY + 0.1])) == "bottom"


def test_an_unknown_behaviour_is_refused():
    with pytest.raises(OptionError, match="unknown behaviour 'sideways' for mountaincar"):
        make_env("mountaincar", behaviour="sideways")


def test_scripted_drivers_start_their_swing_either_way():
    """Pumping with the velocity alone always swings right first; from many starts the shorter way
    up swings left first, and a reward model that never saw it misjudges policies that take it."""
    first_push = set()
    for seed in range(20):
        driver = ScriptedDriver("top", np.random.default_rng(seed))
        driver.noise = 0.0
        first_push.add(driver(driver.hesitation, position=-0.5, velocity=0.0))
    assert first_push == {-1.0, 1.0}
