"""The tabletop objects: twenty bowls (colour x size x shape) and three cups, as the 23 classes of the
research's detector (ids 1-10 round bowls, 11-20 square bowls, 21-23 cups; 0 is "no object").

Pure data, no simulator: the language, the schema, the detector and the geometry all read it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

COLOURS = ("yellow", "red", "green", "blue", "pink")
SIZES = ("small", "large")
SHAPES = ("round", "square")
CUP_COLOURS = ("red", "green", "blue")
RGBA = {
    "yellow": (0.95, 0.85, 0.15, 1.0),
    "red": (0.85, 0.12, 0.12, 1.0),
    "green": (0.15, 0.7, 0.2, 1.0),
    "blue": (0.15, 0.3, 0.9, 1.0),
    "pink": (0.98, 0.55, 0.75, 1.0),
}
# bowl outer half-width (m) and wall height per size; small and large differ by 1.5x in the image
BOWL_HALF_WIDTH = {"small": 0.055, "large": 0.08}
BOWL_HEIGHT = {"small": 0.035, "large": 0.045}
CUP_RADIUS, CUP_HEIGHT = 0.032, 0.1  # the Robotiq 85 closes on a 64 mm cup with room to spare
NUM_CLASSES = 23


@dataclass(frozen=True)
class ObjectKind:
    """One of the 23 classes: a bowl (colour, size, shape) or a cup (colour)."""

    class_id: int
    kind: str  # "bowl" or "cup"
    colour: str
    size: str = ""
    shape: str = ""

    @property
    def name(self) -> str:
        if self.kind == "cup":
            return f"{self.colour}_cup"
        return f"{self.size}_{self.shape}_{self.colour}_bowl"

    @property
    def half_width(self) -> float:
        return CUP_RADIUS if self.kind == "cup" else BOWL_HALF_WIDTH[self.size]

    @property
    def height(self) -> float:
        return CUP_HEIGHT if self.kind == "cup" else BOWL_HEIGHT[self.size]


def _classes() -> tuple[ObjectKind, ...]:
    kinds = []
    for shape in SHAPES:  # ids 1-10 round, 11-20 square; colour-major as the research's list
        for colour in COLOURS:
            for size in SIZES:
                kinds.append(ObjectKind(len(kinds) + 1, "bowl", colour, size, shape))
    for colour in CUP_COLOURS:
        kinds.append(ObjectKind(len(kinds) + 1, "cup", colour))
    return tuple(kinds)


CLASSES = _classes()
BOWLS = tuple(k for k in CLASSES if k.kind == "bowl")
CUPS = tuple(k for k in CLASSES if k.kind == "cup")
BY_NAME = {k.name: k for k in CLASSES}


def get_class(class_id: int) -> ObjectKind:
    if not 1 <= class_id <= NUM_CLASSES:
        raise ValueError(f"tabletop class ids are 1..{NUM_CLASSES}, got {class_id}")
    return CLASSES[class_id - 1]


# --- scenes -----------------------------------------------------------------------------------
# Where a scene's objects go, in polar coordinates about the acting arm's base (which stands at
# the table edge): a side grasp of a cup needs 0.54-0.66 m of reach (closer, the UR5e cannot point
# its tool outward; `scripts/bench_tabletop.py` checks the expert), bowls may lie nearer or further
# (but not nearer than 0.45 m: on the tuning scenes every pour into a bowl nearer than 0.44 m failed,
# the cup's mouth could not be held over it at the tilt).
# Cups start at 0.54 m: the two tilted grasps among 40 tuning scenes (seeds 4,000,000+) were cups at
# 0.52 and 0.53 m on the arm's outer side, where the path to the pre-grasp pose flipped the wrist.
CUP_REACH, BOWL_REACH = (0.54, 0.66), (0.45, 0.74)
CUP_SPREAD, BOWL_SPREAD = np.radians(32), np.radians(48)  # either side of the line to the table centre
CLEARANCE = 0.035  # between object footprints
CORRIDOR = 0.07  # no other object may lie this close to the path the gripper takes to a cup
APPROACH = 0.14  # m the gripper backs off from a cup before it approaches it


@dataclass(frozen=True)
class ScenePlan:
    """Which objects, where (xy, yaw), and the instruction's targets."""

    objects: tuple[tuple[ObjectKind, tuple[float, float], float], ...]
    cup: ObjectKind  # the cup to pick (and pour from)
    bowl: ObjectKind  # the bowl to pour into
    amount: str  # "little" or "everything"


def footprint(kind: ObjectKind) -> float:
    """Radius of the circle that holds the object's footprint."""
    return kind.half_width * (np.sqrt(2) if kind.shape == "square" else 1.0)


def sample_scene(rng: np.random.Generator, base_xy: np.ndarray, towards: np.ndarray) -> ScenePlan:
    """1-2 cups and 2-4 bowls (at most 6 objects), distinct classes, placed without overlap inside
    the acting arm's reach, nothing in the way of a cup's approach."""
    heading = np.arctan2(*(towards - base_xy)[::-1])
    for _ in range(1000):
        cups = list(rng.choice(len(CUPS), size=int(rng.integers(1, 3)), replace=False))
        bowls = list(rng.choice(len(BOWLS), size=int(rng.integers(2, 5)), replace=False))
        kinds = [CUPS[i] for i in cups] + [BOWLS[i] for i in bowls]
        placed: list[tuple[ObjectKind, np.ndarray, float]] = []
        for kind in kinds:
            reach, spread = (CUP_REACH, CUP_SPREAD) if kind.kind == "cup" else (BOWL_REACH, BOWL_SPREAD)
            for _ in range(50):
                radius, angle = rng.uniform(*reach), heading + rng.uniform(-spread, spread)
                xy = base_xy + radius * np.array([np.cos(angle), np.sin(angle)])
                if _fits(kind, xy, placed, base_xy):
                    placed.append((kind, xy, float(rng.uniform(-np.pi / 4, np.pi / 4))))
                    break
            else:
                break
        if len(placed) == len(kinds):
            objects = tuple((k, (float(xy[0]), float(xy[1])), yaw) for k, xy, yaw in placed)
            cup = CUPS[cups[int(rng.integers(len(cups)))]]
            bowl = BOWLS[bowls[int(rng.integers(len(bowls)))]]
            return ScenePlan(objects, cup, bowl, ("little", "everything")[int(rng.integers(2))])
    raise RuntimeError("could not place a tabletop scene in 1000 tries")


def _fits(kind: ObjectKind, xy: np.ndarray, placed: list, base_xy: np.ndarray) -> bool:
    if np.abs(xy).max() > 0.4 - footprint(kind):  # on the 0.8 m table
        return False
    for other, other_xy, _ in placed:
        if np.linalg.norm(xy - other_xy) < footprint(kind) + footprint(other) + CLEARANCE:
            return False
        # nothing, the other cup included, in the way of a cup's approach (a finger that met the
        # other cup on the way in slipped the grasp on a tuning scene)
        for cup, cup_xy, thing, thing_xy in ((kind, xy, other, other_xy), (other, other_xy, kind, xy)):
            if cup.kind != "cup":
                continue
            if distance_to_approach(thing_xy, base_xy, cup_xy) < footprint(thing) + CORRIDOR:
                return False
    return True


def distance_to_approach(point: np.ndarray, base_xy: np.ndarray, cup_xy: np.ndarray) -> float:
    """Distance from `point` to the gripper's approach segment (from APPROACH + 0.1 m before the cup)."""
    direction = (cup_xy - base_xy) / np.linalg.norm(cup_xy - base_xy)
    start = cup_xy - (APPROACH + 0.1) * direction
    t = np.clip((point - start) @ direction / (APPROACH + 0.1), 0.0, 1.0)
    return float(np.linalg.norm(point - (start + t * (APPROACH + 0.1) * direction)))
