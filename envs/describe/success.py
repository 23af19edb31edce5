"""The describe success predicates: did the expert do what its description will say?

A description is a label, so a demonstration counts only if everything it states happened:

- pick: the agent holds the object, lifted off the table, and the other arm does not;
- pour: balls left the container, more than half of them lie in the named bowl, and what left is
  the amount stated (the tabletop's "little" / "everything" classes);
- exchange: the taker holds the object in the air and the giver has let go;
- open: the saucepan's lid lies beside the pan, on the table, and neither arm holds it;
- twist: the lid is off its thread and lifted clear of the jar, and the holder still holds the jar.

They read only the world's ground truth, never what the expert meant to do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common.features import ARMS, other_arm
from ..common.world import TABLE_TOP
from ..tabletop.success import amount_class
from .models import SAUCEPAN_LID, THREAD_LENGTH
from .scene import ScenePlan
from .world import DescribeWorld

LIFTED = 0.08  # m the object's bottom is above the table: held up, not dragged
LID_CLEAR = 0.05  # m the jar's lid is above its seat once unscrewed and lifted
LID_RESTING = 0.02  # m: the saucepan's lid lies on the table within this of its thickness


@dataclass(frozen=True)
class Outcome:
    """A predicate's verdict and the measurements it was made from (recorded with the episode)."""

    success: bool
    measures: dict


def outcome(world: DescribeWorld, plan: ScenePlan) -> Outcome:
    """The verdict for `plan`'s task on the world as it is now (the episode's last frame)."""
    return {"pick": _pick, "pour": _pour, "exchange": _exchange, "open": _open, "twist": _twist}[plan.task](
        world, plan
    )


def _lifted(world: DescribeWorld, kind: str) -> float:
    """How high the object's bottom is above the table (m)."""
    return float(world.object_position(kind)[2] - world.shapes[kind].height / 2 - TABLE_TOP[2])


def _pick(world, plan) -> Outcome:
    held = world.held_by(plan.agent, plan.acted)
    other = world.held_by(other_arm(plan.agent), plan.acted)
    lift = _lifted(world, plan.acted)
    return Outcome(held and not other and lift > LIFTED, {"held": held, "lifted_m": round(lift, 3)})


def _exchange(world, plan) -> Outcome:
    taken = world.held_by(other_arm(plan.agent), plan.acted)
    released = not world.held_by(plan.agent, plan.acted)
    lift = _lifted(world, plan.acted)
    return Outcome(
        taken and released and lift > LIFTED,
        {"taken": taken, "released": released, "lifted_m": round(lift, 3)},
    )


def _pour(world, plan) -> Outcome:
    left = ~world.balls_inside(plan.acted)
    in_target = left & world.balls_inside(plan.target)
    poured = int(left.sum())
    delivered = amount_class(poured / len(left))
    success = poured > 0 and in_target.sum() > poured / 2 and delivered == plan.amount
    return Outcome(
        bool(success), {"poured": poured, "in_target": int(in_target.sum()), "amount_delivered": delivered}
    )


def _open(world, plan) -> Outcome:
    lid, pan = world.object_position("saucepan_lid"), world.object_position("saucepan")
    apart = float(np.linalg.norm(lid[:2] - pan[:2]))
    resting = lid[2] - TABLE_TOP[2] < SAUCEPAN_LID["thickness"] / 2 + LID_RESTING
    released = not any(world.held_by(arm, "saucepan_lid") for arm in ARMS)
    off = apart > world.shapes["saucepan"].radius + SAUCEPAN_LID["radius"] / 2
    return Outcome(bool(off and resting and released), {"apart_m": round(apart, 3), "resting": bool(resting)})


def _twist(world, plan) -> Outcome:
    freed = not world.thread_engaged()
    height = world.lid_height()
    holding = world.held_by(other_arm(plan.agent), "jar")
    return Outcome(
        bool(freed and height > THREAD_LENGTH + LID_CLEAR and holding),
        {"freed": freed, "lid_height_m": round(height, 3), "jar_held": holding},
    )
