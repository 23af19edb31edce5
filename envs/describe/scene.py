"""Describe scenes: which objects, where and in which colours, and the features the episode's
description will state. Pure numpy: the suite, the tests and the held-out checks read it.

The acted object lies where the acting arm's expert reaches it (a grasp from above 0.35-0.70 m
from its base; the pour's side grasp and bowl in the tabletop's bands), one to three distractors
of other kinds around it, nothing overlapping, nothing in a side grasp's way. The direction the
description states is where on the table the task happened, as the overview camera sees it (the
left robot stands on the image's left, at -y): the picked object, the bowl poured into, the
saucepan opened.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..common.features import ARMS, other_arm
from ..tabletop.objects import BOWL_REACH, BOWL_SPREAD, CLEARANCE, CORRIDOR, CUP_REACH, CUP_SPREAD
from .expert import LID_SET_DOWN
from .language import COLOURS, HELD_OUT, TASKS
from .objects import BOWLS, HELD, POURABLE, SAUCEPAN_COLOUR, VARIANTS
from .world import READY_REACH, Placement

TOP_REACH = (0.35, 0.70)  # m from the base: a grasp from above (pick, exchange, open)
TOP_SPREAD = np.radians(40)
TABLE_HALF = 0.4
MIDDLE = 0.1  # |y| below this: the middle of the table
DISTRACTORS = (1, 3)
# a side grasp's arm comes down low over the whole line from its base to the object (a mug 0.42 m
# out and 0.15 m off that line stopped a shoulder on its way to a glass 0.6 m out): from this far
# beyond the base on, it must be clear
SWEEP_START = 0.25
# an arm reaching down for an object within this of the other arm's waiting tool hits that arm
WAITING_CLEARANCE = 0.16
LID_SPOT = "lid spot"  # a placement kept clear for the open expert's lid, not an object


class SceneError(ValueError):
    """A scene that cannot be asked for: an unknown task or arm, a held-out pair out of place."""


@dataclass(frozen=True)
class ScenePlan:
    task: str
    agent: str  # the arm that acts (exchange: the giver; twist: the one that unscrews)
    placements: tuple[Placement, ...]
    acted: str  # the object acted on
    features: dict[str, str] = field(default_factory=dict)  # what the description states
    target: str | None = None  # pour: the bowl
    amount: str | None = None  # pour: "little" or "everything"


def objects_for(task: str, held_out: bool) -> tuple[str, ...]:
    """The objects a task acts on in training scenes, or (`held_out`) in the generalization test:
    the research kept the glass out of exchange and the jar out of pour."""
    if task not in TASKS:
        raise SceneError(f"unknown task {task!r}; choose from {TASKS}")
    allowed = {"pick": HELD, "pour": POURABLE, "exchange": HELD, "open": ("saucepan",), "twist": ("jar",)}[
        task
    ]
    if held_out:
        if task not in HELD_OUT:
            raise SceneError(f"{task} has no held-out object; only {sorted(HELD_OUT)} do")
        return (HELD_OUT[task],)
    return tuple(kind for kind in allowed if kind != HELD_OUT.get(task))


def direction(xy: tuple[float, float] | np.ndarray) -> str:
    """Where on the table, as the overview camera sees it."""
    return "left" if xy[1] < -MIDDLE else "right" if xy[1] > MIDDLE else "middle"


def footprint(kind: str) -> float:
    """Radius of the circle that holds an object's footprint in either variant (known or novel,
    so one seed lays out the same scene with both; the saucepan's handle left out: it points away
    from the arm); the spot the saucepan's lid is put down on counts as the pan."""
    kind = "saucepan" if kind == LID_SPOT else kind
    return max(
        shape.radius or float(np.hypot(shape.half_width, shape.half_depth))
        for shape in (v[kind] for v in VARIANTS.values())
    )


def sample_scene(
    rng: np.random.Generator,
    task: str,
    agent: str,
    bases: dict[str, np.ndarray],
    held_out: bool = False,
    rotate: float = 0.0,
    acted: str | None = None,
) -> ScenePlan:
    """A scene for `task` done by `agent`, the arms standing at `bases` (arm -> xy). The acted
    object stands square to the table (the saucepan's handle pointing away from the arm), or
    turned by up to `rotate` degrees either way, and the grasps from above turn with it; `acted`
    names the object (any the task acts on by default)."""
    if agent not in ARMS:
        raise SceneError(f"unknown arm {agent!r}; choose from {ARMS}")
    other = other_arm(agent)
    candidates = objects_for(task, held_out)
    if acted is not None and acted not in candidates:
        raise SceneError(f"{task} {'tests' if held_out else 'trains'} on {candidates}; got {acted!r}")
    chosen = acted
    for _ in range(1000):
        drawn = candidates[int(rng.integers(len(candidates)))]  # drawn even when named: same layouts
        acted = chosen or drawn
        # drawn whatever `rotate` is, so that a seed lays out the same scene turned or not
        turned = float(np.radians(rotate) * rng.uniform(-1.0, 1.0))
        placed: list[tuple[str, np.ndarray, float]] = []
        corridors: list[tuple] = []  # (base, object xy) of each side grasp
        if task == "pour":
            xy = _in_band(rng, bases[agent], CUP_REACH, CUP_SPREAD)
            bowl = BOWLS[int(rng.integers(len(BOWLS)))]
            bowl_xy = _in_band(rng, bases[agent], BOWL_REACH, BOWL_SPREAD)
            if not (
                _fits(acted, xy, placed, [])
                and _fits(bowl, bowl_xy, [(acted, xy, 0.0)], [(bases[agent], xy)])
            ):
                continue
            placed += [
                (acted, xy, turned + _square(task, acted, xy, bases[agent])),
                (bowl, bowl_xy, _yaw(rng)),
            ]
            corridors.append((bases[agent], xy))
        elif task == "twist":  # the holder's side grasp; the other arm unscrews from above
            xy = _in_band(rng, bases[other], CUP_REACH, np.radians(20))
            placed.append((acted, xy, turned))
            corridors.append((bases[other], xy))
        else:
            xy = _in_band(rng, bases[agent], TOP_REACH, TOP_SPREAD)
            if (
                not _fits(acted, xy, [], [])
                or np.linalg.norm(xy - waiting_tool(bases[other])) < WAITING_CLEARANCE
            ):
                continue
            yaw = turned + _square(task, acted, xy, bases[agent])
            placed.append((acted, xy, yaw))
            if task == "open":  # where the lid goes down must be clear and on the table
                towards = (bases[agent] - xy) / np.linalg.norm(bases[agent] - xy)
                placed.append((LID_SPOT, xy + LID_SET_DOWN * towards, 0.0))
        if any(np.abs(p).max() > TABLE_HALF - footprint(k) for k, p, _ in placed):
            continue
        if not _add_distractors(rng, placed, corridors):
            continue
        return _plan(rng, task, agent, placed, acted)
    raise RuntimeError(f"could not place a {task} scene for the {agent} arm in 1000 tries")


def _plan(rng, task: str, agent: str, placed: list, acted: str) -> ScenePlan:
    colours = {}
    for kind, _, _ in placed:
        colours[kind] = SAUCEPAN_COLOUR if kind == "saucepan" else COLOURS[int(rng.integers(len(COLOURS)))]
    placements = tuple(
        Placement(k, colours[k], (float(p[0]), float(p[1])), y) for k, p, y in placed if k != LID_SPOT
    )
    where = {p.kind: p for p in placements}
    features = {"agent": agent, "object": acted}
    if acted != "saucepan":
        features["colour"] = colours[acted]
    target = amount = None
    if task == "pour":
        target = next(p.kind for p in placements if p.kind in BOWLS)
        amount = ("little", "everything")[int(rng.integers(2))]
        features.update(
            target=target,
            target_colour=colours[target],
            quantity=amount,
            direction=direction(where[target].xy),
        )
    elif task in ("pick", "open"):
        features["direction"] = direction(where[acted].xy)
    return ScenePlan(task, agent, placements, acted, features, target, amount)


def waiting_tool(base: np.ndarray) -> np.ndarray:
    """Where an arm's tool waits (xy) while the other acts: `READY_REACH` towards the table's centre."""
    return base - READY_REACH * base / np.linalg.norm(base)


def _add_distractors(rng, placed: list, corridors: list) -> bool:
    used = {k for k, _, _ in placed}
    others = [k for k in (*HELD, *BOWLS) if k not in used]
    for kind in rng.choice(others, size=int(rng.integers(DISTRACTORS[0], DISTRACTORS[1] + 1)), replace=False):
        for _ in range(50):
            xy = rng.uniform(-TABLE_HALF + footprint(kind), TABLE_HALF - footprint(kind), 2)
            if _fits(str(kind), xy, placed, corridors):
                placed.append((str(kind), xy, _yaw(rng)))
                break
        else:
            return False
    return True


def _fits(kind: str, xy: np.ndarray, placed: list, corridors: list) -> bool:
    for other, other_xy, _ in placed:
        if np.linalg.norm(xy - other_xy) < footprint(kind) + footprint(other) + CLEARANCE:
            return False
    for base, approached in corridors:  # nothing under the arm on its way to a side grasp
        if _distance_to_path(xy, base, approached) < footprint(kind) + CORRIDOR:
            return False
    return True


def _distance_to_path(point: np.ndarray, base: np.ndarray, goal: np.ndarray) -> float:
    """From `point` to the line the arm sweeps over from `SWEEP_START` beyond its base to `goal`."""
    heading = (goal - base) / np.linalg.norm(goal - base)
    start = base + SWEEP_START * heading
    length = float(np.linalg.norm(goal - start))
    t = np.clip((point - start) @ heading / length, 0.0, 1.0)
    return float(np.linalg.norm(point - (start + t * length * heading)))


def _in_band(rng, base: np.ndarray, reach: tuple[float, float], spread: float) -> np.ndarray:
    """A point `reach` from `base`, within `spread` of the line to the table's centre."""
    heading = np.arctan2(-base[1], -base[0])
    radius, angle = rng.uniform(*reach), heading + rng.uniform(-spread, spread)
    return base + radius * np.array([np.cos(angle), np.sin(angle)])


def _yaw(rng) -> float:
    return float(rng.uniform(-np.pi / 4, np.pi / 4))


def _square(task: str, kind: str, xy: np.ndarray, base: np.ndarray) -> float:
    """The acted object's yaw when it stands square to the acting arm at `base`: a handle (its
    local +x) points away from the arm for the pour's side grasp and the saucepan, towards it for
    a grasp from above (so that an exchange's taker, coming from the other side, does not meet
    it); the fingers then close across the handle's line, not on it."""
    if kind == "saucepan" or (kind == "mug" and task == "pour"):
        return _away_from(base, xy)
    if kind == "mug":
        return _away_from(base, xy) + np.pi
    return 0.0


def _away_from(base: np.ndarray, xy: np.ndarray) -> float:
    """The yaw that points an object's local +x (the saucepan's handle) away from `base`."""
    away = xy - base
    return float(np.arctan2(away[1], away[0]))
