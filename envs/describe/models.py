"""The describe objects as MuJoCo bodies, built from the tabletop suite's parts (staves, bowls, balls).

Every object but the bowls and the saucepan has a free joint. Hollow ones are a base disk and box
staves. Two lids are real mechanisms: the jar's screws on (a hinge and a slide about the jar's axis,
coupled by a joint equality: it rises one `THREAD_PITCH` per turn, and comes free once it has
risen `THREAD_LENGTH`), the saucepan's rests loose on the rim and lifts off by its knob.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
from robosuite.models.objects import CompositeObject

from ..tabletop.objects import BOWL_HALF_WIDTH, ObjectKind
from ..tabletop.scene import WALL, bowl_geoms, composite, staves
from .objects import BOWLS, RGBA, SAUCEPAN_COLOUR, STATIC, Shape, body_name

THREAD_PITCH = 0.008  # m the jar's lid rises per turn
THREAD_LENGTH = 0.008  # one turn frees it
# the thread's coupling is a soft constraint whose stiffness scales with the coupled dofs' inertia:
# a 50 g lid's own is too small (the coupling gave way under the gripper's push, or went unstable)
LID_TURN_ARMATURE, LID_RISE_ARMATURE = 1e-3, 0.5  # kg m^2, kg
LID_THREAD_FRICTION = 0.05  # N m the thread resists turning with
JAR_LID = {"radius": 0.038, "height": 0.025, "mass": 0.05}
SAUCEPAN_LID = {"radius": 0.088, "thickness": 0.006, "knob_radius": 0.014, "knob_height": 0.03}
STAVES = 12
FRICTION = (1.5, 0.01, 0.001)  # the tabletop cup's
MASS = {"cup": 0.12, "mug": 0.2, "glass": 0.15, "jar": 0.25, "bottle": 0.3, "can": 0.25, "box": 0.2}
IDENTITY = (1.0, 0.0, 0.0, 0.0)


def _hollow_cylinder(radius: float, height: float) -> list[tuple]:
    """(type, centre, size, quat) of a base disk and walls, centred on the object's middle."""
    walls = staves(radius - WALL / 2, height - WALL, STAVES, WALL - height / 2)
    return [("cylinder", (0.0, 0.0, WALL / 2 - height / 2), (radius, WALL / 2), IDENTITY)] + [
        ("box", c, s, q) for c, s, q in walls
    ]


def object_geoms(kind: str, shape: Shape) -> list[tuple]:
    """An object's geoms in its body frame: centred for held objects, base at z=0 for the bowls
    and the saucepan (as the tabletop bowls)."""
    r, h = shape.radius, shape.height
    if kind in BOWLS:  # the tabletop's bowls: large ones, or (novel shapes) small ones
        size = "large" if max(r, shape.half_width) >= BOWL_HALF_WIDTH["large"] else "small"
        return bowl_geoms(ObjectKind(0, "bowl", "red", size, kind.split()[0]))
    if kind == "saucepan":
        pan = [(t, (c[0], c[1], c[2] + h / 2), s, q) for t, c, s, q in _hollow_cylinder(r, h)]
        return [*pan, ("box", (r + 0.06, 0.0, h - 0.01), (0.06, 0.012, 0.006), IDENTITY)]  # the handle
    if kind == "box":
        return [("box", (0.0, 0.0, 0.0), (shape.half_width, shape.half_depth, h / 2), IDENTITY)]
    if not shape.hollow:
        body = [("cylinder", (0.0, 0.0, 0.0), (r, h / 2), IDENTITY)]
        if kind == "bottle":  # a neck above the body, grasped around the body
            body.append(("cylinder", (0.0, 0.0, h / 2 + 0.02), (0.012, 0.02), IDENTITY))
        return body
    geoms = _hollow_cylinder(r, h)
    if kind == "mug":
        geoms.append(("box", (r + 0.012, 0.0, 0.0), (0.012, 0.005, h / 3), IDENTITY))
    return geoms


def make_object(kind: str, shape: Shape) -> CompositeObject:
    """One object's body of `shape` in a default colour (a scene repaints it)."""
    geoms = object_geoms(kind, shape)
    static = kind in STATIC
    half = shape.radius or max(shape.half_width, shape.half_depth)
    size = (half, half, shape.height / 2 + (WALL if static else 0.0))
    colour = RGBA[SAUCEPAN_COLOUR if kind == "saucepan" else "red"]
    if static:
        return composite(body_name(kind), geoms, size, FRICTION, colour, joints=None)
    volume = sum(np.pi * s[0] ** 2 * 2 * s[1] if t == "cylinder" else 8 * np.prod(s) for t, _, s, _ in geoms)
    return composite(
        body_name(kind), geoms, size, FRICTION, colour, density=float(MASS[kind] / volume), joints="default"
    )


def add_jar_lid(
    worldbody: ET.Element, equality: ET.Element, jar_body: str, height: float, rgba: tuple
) -> None:
    """The jar's screw lid: a child body of the jar on a hinge and a slide along its axis, the
    slide following the hinge (`THREAD_PITCH` per turn) through a joint equality named "thread"."""
    jar = worldbody.find(f".//body[@name='{jar_body}']")
    lid = ET.SubElement(jar, "body", name="jar_lid", pos=f"0 0 {height / 2 + JAR_LID['height'] / 2}")
    ET.SubElement(
        lid,
        "joint",
        name="jar_lid_turn",
        type="hinge",
        axis="0 0 1",
        armature=str(LID_TURN_ARMATURE),
        frictionloss=str(LID_THREAD_FRICTION),
        damping="0.002",
    )
    ET.SubElement(
        lid,
        "joint",
        name="jar_lid_rise",
        type="slide",
        axis="0 0 1",
        range="0 0.3",
        limited="true",
        armature=str(LID_RISE_ARMATURE),
    )
    ET.SubElement(
        lid,
        "geom",
        name="jar_lid_geom",
        type="cylinder",
        size=f"{JAR_LID['radius']} {JAR_LID['height'] / 2}",
        mass=str(JAR_LID["mass"]),
        rgba=" ".join(map(str, rgba)),
        friction=" ".join(map(str, FRICTION)),
    )
    ET.SubElement(
        equality,
        "joint",
        name="thread",
        joint1="jar_lid_rise",
        joint2="jar_lid_turn",
        polycoef=f"0 {THREAD_PITCH / (2 * np.pi)} 0 0 0",
        solref="0.004 1",
        solimp="0.99 0.999 0.0005",
    )


def make_saucepan_lid() -> CompositeObject:
    """The saucepan's loose lid: a disk with a knob on top, free to lift off (origin at its centre)."""
    lid = SAUCEPAN_LID
    geoms = [
        ("cylinder", (0.0, 0.0, 0.0), (lid["radius"], lid["thickness"] / 2), IDENTITY),
        (
            "cylinder",
            (0.0, 0.0, lid["thickness"] / 2 + lid["knob_height"] / 2),
            (lid["knob_radius"], lid["knob_height"] / 2),
            IDENTITY,
        ),
    ]
    size = (lid["radius"], lid["radius"], lid["thickness"] + lid["knob_height"])
    return composite(
        "saucepan_lid", geoms, size, FRICTION, RGBA[SAUCEPAN_COLOUR], density=800.0, joints="default"
    )
