"""The insertion scene: a bracket with four grommets, carried by both arms onto four fixed pegs.

Bracket frame: origin at the centre of the plate, x across the arms' line, y along it (the left
arm grips the handle at -y, the right arm the one at +y), z up.
"""

from __future__ import annotations

import numpy as np
from robosuite.models.objects import CompositeObject

from ..common.world import TABLE_TOP

PLATE_THICKNESS = 0.01
GROMMETS = np.array([[-0.05, -0.13], [0.05, -0.13], [-0.05, 0.13], [0.05, 0.13]])  # hole centres, xy
HOLE_HALF_WIDTH = 0.0105  # square hole; with the peg radius: 2.5 mm clearance each side
PEG_RADIUS = 0.008
PEG_HEIGHT = 0.04  # above the table top
RAIL_HALF_WIDTH = 0.02  # rails along y through the grommets
PLATE_HALF_LENGTH = 0.17  # rails end here; end plates with the handles beyond
END_PLATE = 0.03  # length of each end plate along y
HANDLE = np.array([0.03, 0.025, 0.05])  # full size; fingers close along x
BRACKET_MASS = 0.3  # kg
PEG_CENTRE = np.array([0.06, 0.0])  # on the table, xy
START_CENTRE = np.array([-0.08, 0.0, 0.06 + PEG_HEIGHT + PLATE_THICKNESS / 2])  # xy, height above table
BRACKET_RGBA = (0.95, 0.55, 0.1, 1.0)  # orange
HANDLE_RGBA = (0.2, 0.35, 0.75, 1.0)  # blue
PEG_RGBA = (0.35, 0.35, 0.38, 1.0)  # dark grey
# tool centre point of each gripper in the bracket frame when it holds its handle
GRASP_HEIGHT = PLATE_THICKNESS / 2 + 0.032
GRASP = {
    "left": np.array([0.0, -(PLATE_HALF_LENGTH + END_PLATE / 2), GRASP_HEIGHT]),
    "right": np.array([0.0, PLATE_HALF_LENGTH + END_PLATE / 2, GRASP_HEIGHT]),
}


def _box(x0, x1, y0, y1, z0, z1):
    """(centre, half-size) of an axis-aligned box given by its extents."""
    return ((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2), ((x1 - x0) / 2, (y1 - y0) / 2, (z1 - z0) / 2)


def bracket_boxes() -> list[tuple[tuple, tuple, str]]:
    """The bracket as boxes: two rails with a square hole at each grommet, end plates, handles."""
    z0, z1 = -PLATE_THICKNESS / 2, PLATE_THICKNESS / 2
    h, w, L = HOLE_HALF_WIDTH, RAIL_HALF_WIDTH, PLATE_HALF_LENGTH
    boxes = []
    hole_ys = sorted(set(GROMMETS[:, 1]))
    for xc in sorted(set(GROMMETS[:, 0])):
        # rail segments between the holes
        edges = [-L] + [e for y in hole_ys for e in (y - h, y + h)] + [L]
        for y0, y1 in zip(edges[0::2], edges[1::2], strict=True):
            boxes.append((*_box(xc - w, xc + w, y0, y1, z0, z1), "plate"))
        # the two sides of each hole
        for y in hole_ys:
            boxes.append((*_box(xc - w, xc - h, y - h, y + h, z0, z1), "plate"))
            boxes.append((*_box(xc + h, xc + w, y - h, y + h, z0, z1), "plate"))
    x_extent = np.abs(GROMMETS[:, 0]).max() + w
    boxes.append((*_box(-x_extent, x_extent, -0.01, 0.01, z0, z1), "plate"))  # middle cross bar
    for sign in (-1, 1):
        y0, y1 = sorted((sign * L, sign * (L + END_PLATE)))
        boxes.append((*_box(-x_extent, x_extent, y0, y1, z0, z1), "plate"))
        yc = sign * (L + END_PLATE / 2)
        boxes.append(
            (
                *_box(
                    -HANDLE[0] / 2, HANDLE[0] / 2, yc - HANDLE[1] / 2, yc + HANDLE[1] / 2, z1, z1 + HANDLE[2]
                ),
                "handle",
            )
        )
    return boxes


def make_bracket() -> CompositeObject:
    boxes = bracket_boxes()
    volume = sum(8 * np.prod(size) for _, size, _ in boxes)
    return CompositeObject(
        name="bracket",
        total_size=(0.1, 0.22, 0.04),
        geom_types=["box"] * len(boxes),
        geom_sizes=[size for _, size, _ in boxes],
        geom_locations=[centre for centre, _, _ in boxes],
        geom_names=[f"{part}{i}" for i, (_, _, part) in enumerate(boxes)],
        geom_rgbas=[HANDLE_RGBA if part == "handle" else BRACKET_RGBA for _, _, part in boxes],
        geom_frictions=[
            (1.5, 0.01, 0.001) if part == "handle" else (0.4, 0.005, 0.0001) for *_, part in boxes
        ],
        density=float(BRACKET_MASS / volume),
        locations_relative_to_center=True,
        joints="default",
    )


def peg_positions() -> np.ndarray:
    """World xyz of each peg's axis at the table top, in grommet order."""
    xy = PEG_CENTRE + GROMMETS
    return np.column_stack([xy, np.full(len(xy), TABLE_TOP[2])])


def make_pegs() -> CompositeObject:
    """Four capsules fixed to the table (no joint); their rounded tops act as chamfers."""
    half_cylinder = (PEG_HEIGHT - PEG_RADIUS) / 2
    pegs = CompositeObject(
        name="pegs",
        total_size=(0.1, 0.2, PEG_HEIGHT / 2),
        geom_types=["capsule"] * len(GROMMETS),
        geom_sizes=[(PEG_RADIUS, half_cylinder)] * len(GROMMETS),
        geom_locations=[(x, y, half_cylinder) for x, y in GROMMETS],
        geom_names=[f"peg{i}" for i in range(len(GROMMETS))],
        geom_rgbas=[PEG_RGBA] * len(GROMMETS),
        geom_frictions=[(0.4, 0.005, 0.0001)] * len(GROMMETS),
        locations_relative_to_center=True,
        joints=None,
    )
    pegs.get_obj().set("pos", f"{PEG_CENTRE[0]} {PEG_CENTRE[1]} {TABLE_TOP[2]}")
    return pegs
