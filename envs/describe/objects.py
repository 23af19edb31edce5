"""The describe suite's ten objects: their shapes and the six colours a scene paints them in.

One body per object in the world; a scene picks each object's colour at reset (colour is paint, not
geometry), so the ten bodies serve all 55 object-colour pairs. The saucepan comes in one colour.
Sizes fit the Robotiq 85 (85 mm stroke): every held object is grasped across at most 76 mm.

Pure data, no simulator: the language, the world and the labels all read it.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..tabletop.objects import RGBA as TABLETOP_RGBA
from .language import OBJECTS

RGBA = {**TABLETOP_RGBA, "orange": (0.95, 0.5, 0.1, 1.0)}
SAUCEPAN_COLOUR = "blue"  # the saucepan is unique (the research's too)


@dataclass(frozen=True)
class Shape:
    """An object's outer shape: a cylinder of `radius` or a box of `half_width` x `half_depth`."""

    height: float
    radius: float = 0.0
    half_width: float = 0.0
    half_depth: float = 0.0
    hollow: bool = False  # open at the top, with walls: it can hold the pouring balls
    lid: str = ""  # "screw" (the jar) or "loose" (the saucepan)

    @property
    def grasp_width(self) -> float:
        return 2 * self.radius if self.radius else 2 * self.half_depth


SHAPES: dict[str, Shape] = {
    "cup": Shape(height=0.10, radius=0.032, hollow=True),
    "mug": Shape(height=0.09, radius=0.036, hollow=True),  # and a handle
    "glass": Shape(height=0.12, radius=0.029, hollow=True),
    "jar": Shape(height=0.09, radius=0.036, hollow=True, lid="screw"),
    "bottle": Shape(height=0.15, radius=0.03),  # and a neck
    "can": Shape(height=0.11, radius=0.033),
    "box": Shape(height=0.09, half_width=0.035, half_depth=0.025),
    "round bowl": Shape(height=0.045, radius=0.08, hollow=True),
    "square bowl": Shape(height=0.045, half_width=0.08, half_depth=0.08, hollow=True),
    "saucepan": Shape(height=0.07, radius=0.085, hollow=True, lid="loose"),  # and a handle
}
# `objects=novel`: geometric variants of every object, same colours (the research's novel objects);
# the bowls are the tabletop's small ones, the jar keeps its radius (its lid screws on)
NOVEL_SHAPES: dict[str, Shape] = {
    **SHAPES,
    "cup": Shape(height=0.12, radius=0.028, hollow=True),
    "mug": Shape(height=0.10, radius=0.032, hollow=True),
    "glass": Shape(height=0.10, radius=0.034, hollow=True),
    "jar": Shape(height=0.11, radius=0.036, hollow=True, lid="screw"),
    "bottle": Shape(height=0.17, radius=0.027),
    "can": Shape(height=0.09, radius=0.037),
    "box": Shape(height=0.11, half_width=0.03, half_depth=0.022),
    "round bowl": Shape(height=0.035, radius=0.055, hollow=True),
    "square bowl": Shape(height=0.035, half_width=0.055, half_depth=0.055, hollow=True),
    "saucepan": Shape(height=0.085, radius=0.085, hollow=True, lid="loose"),
}
VARIANTS = {"known": SHAPES, "novel": NOVEL_SHAPES}
BOWLS = ("round bowl", "square bowl")
STATIC = (*BOWLS, "saucepan")  # no joint: a scene places them by moving the body
HELD = tuple(name for name in OBJECTS if name not in STATIC)  # what a gripper holds
POURABLE = tuple(name for name in HELD if SHAPES[name].hollow)


def body_name(kind: str) -> str:
    """The MuJoCo name of an object's body ("round bowl" -> "round_bowl")."""
    return kind.replace(" ", "_")
