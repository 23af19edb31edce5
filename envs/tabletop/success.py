"""The tabletop success predicates, exactly as the research scores them, so every language family is
judged the same way (they read only the world's ground truth and what the episode did).

- pick: the target cup is held and lifted at the end AND the object nearest the gripper when it
  closed is the target;
- pour: more than half of the balls that left the cup are inside a bowl AND the bowl nearest at
  the first drop is the target; also the fraction of poured balls inside the target bowl (PIn)
  and the delivered fraction, whose class must match the amount asked for (QDif).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

EVERYTHING_FRACTION = 0.75  # at least this share of the balls delivered reads as "everything"


@dataclass
class EpisodeEvents:
    """What happened during a sub-task that its predicate needs."""

    nearest_at_close: str | None = None  # the object nearest the gripper when it first closed
    first_drop_bowl: str | None = None  # the bowl nearest the first ball that left the cup
    max_tilt_deg: float = 0.0
    # the research's Dst (m): the tcp's distance to the target cup when the gripper first closed, or
    # its horizontal distance to the target bowl's centre when the first ball left the cup
    target_distance: float | None = None
    ball_left: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


def pick_success(target_cup: str, held: bool, lifted: bool, events: EpisodeEvents) -> bool:
    return bool(held and lifted and events.nearest_at_close == target_cup)


@dataclass(frozen=True)
class PourOutcome:
    success: bool
    delivered_fraction: float  # balls that left the cup / balls in it
    fraction_in_target: float  # poured balls inside the target bowl / poured balls
    fraction_in_bowls: float  # poured balls inside any bowl / poured balls
    amount_delivered: str  # "little", "everything" or "none", by EVERYTHING_FRACTION
    first_drop_bowl: str | None


def amount_class(delivered_fraction: float) -> str:
    """What a pour delivered, in the instruction's terms: "none", "little" or "everything"."""
    if delivered_fraction == 0:
        return "none"
    return "everything" if delivered_fraction >= EVERYTHING_FRACTION else "little"


def pour_outcome(
    target_bowl: str, left_cup: np.ndarray, holders: list[str | None], events: EpisodeEvents
) -> PourOutcome:
    """`left_cup`: per ball, whether it left the cup; `holders`: per ball, the bowl it lies in (or None)."""
    poured = int(left_cup.sum())
    in_bowls = sum(1 for gone, bowl in zip(left_cup, holders, strict=True) if gone and bowl is not None)
    in_target = sum(1 for gone, bowl in zip(left_cup, holders, strict=True) if gone and bowl == target_bowl)
    delivered = poured / max(len(left_cup), 1)
    success = poured > 0 and in_bowls > poured / 2 and events.first_drop_bowl == target_bowl
    return PourOutcome(
        bool(success),
        float(delivered),
        in_target / poured if poured else 0.0,
        in_bowls / poured if poured else 0.0,
        amount_class(delivered),
        events.first_drop_bowl,
    )
