"""Describe scenes: reachable, non-overlapping, the held-out pairs only where asked for, and every
feature the task's description needs."""

import numpy as np
import pytest
from mmhub.envs.describe.language import HELD_OUT, TASK_FEATURES, TASKS, describe, parse
from mmhub.envs.describe.scene import (
    CUP_REACH,
    TABLE_HALF,
    TOP_REACH,
    SceneError,
    footprint,
    objects_for,
    sample_scene,
)

BASES = {"left": np.array([0.0, -0.56]), "right": np.array([0.0, 0.56])}  # DualArmWorld's


def scenes(task, agent, count=60, held_out=False):
    rng = np.random.default_rng(0)
    return [sample_scene(rng, task, agent, BASES, held_out) for _ in range(count)]


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("agent", ["left", "right"])
def test_scenes_are_reachable_apart_and_on_the_table(task, agent):
    for plan in scenes(task, agent):
        xy = {p.kind: np.array(p.xy) for p in plan.placements}
        assert len(xy) == len(plan.placements) and 2 <= len(xy) <= 5, "distinct objects, 1-3 distractors"
        for kind, point in xy.items():
            assert np.abs(point).max() <= TABLE_HALF - footprint(kind) + 1e-9
            for other, there in xy.items():
                if other != kind:
                    assert np.linalg.norm(point - there) >= footprint(kind) + footprint(other)
        holder = next(a for a in BASES if a != agent) if task == "twist" else agent
        reach = np.linalg.norm(xy[plan.acted] - BASES[holder])
        band = CUP_REACH if task in ("pour", "twist") else TOP_REACH
        assert band[0] - 1e-9 <= reach <= band[1] + 1e-9


@pytest.mark.parametrize("task", TASKS)
def test_every_scene_states_what_its_description_needs(task):
    rng = np.random.default_rng(1)
    for plan in scenes(task, "left", 20) + scenes(task, "right", 20):
        assert set(plan.features) == set(TASK_FEATURES[task]) - {"action"}
        made = describe(task, plan.features, rng)
        assert parse(made.text).features == {**plan.features, "action": task}


def test_held_out_pairs_appear_only_in_the_generalization_test():
    for task, kind in HELD_OUT.items():
        assert kind not in objects_for(task, held_out=False)
        assert all(plan.acted != kind for agent in BASES for plan in scenes(task, agent, 100))
        assert all(plan.acted == kind for plan in scenes(task, "left", 10, held_out=True))
    with pytest.raises(SceneError, match="pick has no held-out object"):
        objects_for("pick", held_out=True)
    with pytest.raises(SceneError, match="unknown task"):
        objects_for("juggle", held_out=False)


def test_picks_happen_on_every_part_of_the_table():
    seen = {plan.features["direction"] for agent in BASES for plan in scenes("pick", agent, 100)}
    assert seen == {"left", "middle", "right"}
