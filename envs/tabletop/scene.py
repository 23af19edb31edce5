"""The tabletop objects as MuJoCo bodies: static bowls (round or square, small or large) and cups
with free joints, each holding a few balls (the pouring medium: MuJoCo has no granular material).

Bowls never move during an episode, so they have no joint: a scene places the ones it uses by
moving their bodies (`model.body_pos`) and parks the rest under the table, out of sight and out of
contact. Cups are hollow cylinders of box staves around a disk base.
"""

from __future__ import annotations

import numpy as np
from robosuite.models.objects import BallObject, CompositeObject

from .objects import BOWLS, CUP_HEIGHT, CUP_RADIUS, CUPS, RGBA, ObjectKind

WALL = 0.006  # thickness of bowl and cup walls and bases
ROUND_STAVES, CUP_STAVES = 16, 12  # box staves approximating a round wall
NUM_BALLS = 6  # per cup; measured in scripts/bench_tabletop.py (cost grows with the number)
BALL_RADIUS = 0.0085
BALL_MASS = 0.004
CUP_MASS = 0.12
BALL_RGBA = (0.55, 0.35, 0.2, 1.0)  # brown, like coffee beans
FRICTION = (1.0, 0.005, 0.0001)


def staves(radius: float, height: float, count: int, z0: float) -> list[tuple[tuple, tuple, tuple]]:
    """Box staves (centre, half-size, quaternion wxyz) standing on a circle of `radius`."""
    walls = []
    half_length = radius * np.tan(np.pi / count) + WALL / 2  # neighbours overlap: no gap at the joints
    for k in range(count):
        angle = 2 * np.pi * k / count
        centre = (radius * np.cos(angle), radius * np.sin(angle), z0 + height / 2)
        quat = (np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2))
        walls.append((centre, (WALL / 2, half_length, height / 2), quat))
    return walls


def bowl_geoms(kind: ObjectKind) -> list[tuple[str, tuple, tuple, tuple]]:
    """(type, centre, size, quaternion) of a bowl's base and walls, in its frame (base at z=0)."""
    r, h = kind.half_width, kind.height
    geoms = []
    if kind.shape == "round":
        geoms.append(("cylinder", (0.0, 0.0, WALL / 2), (r, WALL / 2), (1.0, 0, 0, 0)))
        geoms += [("box", c, s, q) for c, s, q in staves(r - WALL / 2, h, ROUND_STAVES, WALL)]
    else:
        geoms.append(("box", (0.0, 0.0, WALL / 2), (r, r, WALL / 2), (1.0, 0, 0, 0)))
        for axis in (0, 1):
            for sign in (-1, 1):
                centre = [0.0, 0.0, WALL + h / 2]
                centre[axis] = sign * (r - WALL / 2)
                size = [r, r, h / 2]
                size[axis] = WALL / 2
                geoms.append(("box", tuple(centre), tuple(size), (1.0, 0, 0, 0)))
    return geoms


def composite(
    name: str, geoms: list, total_size: tuple, friction: tuple, rgba: tuple, **extra
) -> CompositeObject:
    """One object from (type, centre, size, quaternion) geoms, all in one colour."""
    return CompositeObject(
        name=name,
        total_size=total_size,
        geom_types=[g[0] for g in geoms],
        geom_sizes=[g[2] for g in geoms],
        geom_locations=[g[1] for g in geoms],
        geom_quats=[g[3] for g in geoms],
        geom_names=[f"part{i}" for i in range(len(geoms))],
        geom_rgbas=[rgba] * len(geoms),
        geom_frictions=[friction] * len(geoms),
        locations_relative_to_center=True,
        **extra,
    )


def make_bowl(kind: ObjectKind) -> CompositeObject:
    size = (kind.half_width, kind.half_width, kind.height / 2 + WALL)
    return composite(kind.name, bowl_geoms(kind), size, FRICTION, RGBA[kind.colour], joints=None)


def make_cup(kind: ObjectKind) -> CompositeObject:
    walls = staves(CUP_RADIUS - WALL / 2, CUP_HEIGHT - WALL, CUP_STAVES, WALL - CUP_HEIGHT / 2)
    geoms = [("cylinder", (0.0, 0.0, WALL / 2 - CUP_HEIGHT / 2), (CUP_RADIUS, WALL / 2), (1.0, 0, 0, 0))]
    geoms += [("box", c, s, q) for c, s, q in walls]
    volume = sum(np.pi * s[0] ** 2 * 2 * s[1] if t == "cylinder" else 8 * np.prod(s) for t, _, s, _ in geoms)
    size = (CUP_RADIUS, CUP_RADIUS, CUP_HEIGHT / 2)
    return composite(
        kind.name,
        geoms,
        size,
        (1.5, 0.01, 0.001),
        RGBA[kind.colour],
        density=float(CUP_MASS / volume),
        joints="default",
    )


def make_balls(container: str, count: int = NUM_BALLS, radius: float = BALL_RADIUS) -> list[BallObject]:
    """`count` pouring balls named after the body they start in, each of BALL_MASS."""
    return [
        BallObject(
            name=f"{container}_ball{i}",
            size=[radius],
            rgba=BALL_RGBA,
            density=BALL_MASS / (4 / 3 * np.pi * radius**3),
            friction=(0.3, 0.005, 0.0001),
            solref=(0.01, 1.0),
            obj_type="collision",
            duplicate_collision_geoms=False,
        )
        for i in range(count)
    ]


def scene_objects(
    balls_per_cup: int = NUM_BALLS, ball_radius: float = BALL_RADIUS
) -> tuple[dict, dict, dict[str, list]]:
    """All 20 bowls, all 3 cups and their balls, keyed by class name."""
    bowls = {k.name: make_bowl(k) for k in BOWLS}
    cups = {k.name: make_cup(k) for k in CUPS}
    balls = {k.name: make_balls(k.name, balls_per_cup, ball_radius) for k in CUPS}
    return bowls, cups, balls
