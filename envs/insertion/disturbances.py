"""Disturbances of the insertion with physical meaning: a partner's hand on the bracket.

Every kind is the same hand: a firm grip on the bracket (a spring-damper as stiff as a person's
grip, `GRIP_STIFFNESS`) that takes the bracket moving and, within `CATCH_TIME`, brings it to the
partner's pace: to rest where it took hold (`hold`), back toward where it started (`pull_back`),
or on toward the pegs slower or faster than the demonstrations went (`slow`, `fast`). The force in
that grip is the interaction force: a robot that goes along with the partner keeps it small, a
robot that follows its own clock pushes through the partner, and a rollout whose force passes
`SAFE_FORCE` is stopped and failed (a protective stop), as a collaborative arm must.

`SAFE_FORCE` comes from the grasp: pushed with a slowly rising force while the arms hold still (at
the suite's default `joint_kp`), the bracket slips in the Robotiq fingers at 18-34 N depending on
the direction (18 N along y, the arms' line, the weakest; `scripts/eval_insertion_expert.py`
measures it). A partner who pushes harder than that wrenches the bracket out of the grasp, so 15 N,
a margin under the weakest direction, is the most the robots may let the interaction reach.
ISO/TS 15066's quasi-static limit for a hand (140 N) is far above: the grasp is what binds.

Written `KIND@STEP:DURATION[,...]`, e.g. `hold@60:40,pull_back@120:30`: from control step STEP for
DURATION steps (steps count from the first action of a rollout, at 20 Hz).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .expert import HOVER_BASE
from .scene import PEG_CENTRE
from .world import spring_wrench

SAFE_FORCE = 15.0  # N: the grasp lets go of the bracket at 18 N (weakest direction)
# a person's hand holding firmly: arm endpoint stiffness runs from a few hundred N/m relaxed to a
# few kN/m braced (Mussa-Ivaldi et al., 1985); stiffer than the compliant arms (0.6 kN/m at the
# bracket along x and y), so a held bracket moves far less than the arms are commanded to
GRIP_STIFFNESS, GRIP_DAMPING = 1500.0, 30.0  # N/m, N s/m
CATCH_TIME = 0.25  # s: a hand taking a moving object brings it to the partner's pace in about this
GRIP_REACH = 0.02  # m: the hand's rotational stiffness is the linear one times this squared
PARTNER_GOAL = np.array([*PEG_CENTRE, HOVER_BASE + 0.014])  # over the pegs, a demonstrator's clearance
# kind: (where the hand takes the bracket: None = nowhere, it holds still; speed in m/s)
KINDS: dict[str, tuple[str | None, float]] = {
    "hold": (None, 0.0),
    "pull_back": ("start", 0.02),  # back toward the start pose
    "slow": ("goal", 0.01),  # on toward the pegs at a third of a demonstrator's carrying speed
    "fast": ("goal", 0.06),  # ... at about twice it
}


class DisturbanceError(ValueError):
    """A disturbance spec that cannot be read."""


@dataclass(frozen=True)
class Disturbance:
    kind: str
    start: int  # control step at which the hand takes hold
    duration: int  # control steps it keeps hold

    def __str__(self) -> str:
        return f"{self.kind}@{self.start}:{self.duration}"


def parse_disturbances(text: str) -> tuple[Disturbance, ...]:
    """`KIND@STEP:DURATION[,...]` -> disturbances in start order; DisturbanceError names the bad part."""
    parsed = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        kind, _, timing = part.partition("@")
        start, _, duration = timing.partition(":")
        if kind not in KINDS:
            raise DisturbanceError(f"unknown disturbance {kind!r} in {part!r}; choose from {tuple(KINDS)}")
        try:
            start_step, steps = int(start), int(duration)
        except ValueError:
            raise DisturbanceError(
                f"disturbance {part!r} must read KIND@STEP:DURATION with whole numbers, e.g. hold@60:40"
            ) from None
        if start_step < 0 or steps < 1:
            raise DisturbanceError(f"disturbance {part!r}: STEP must be >= 0 and DURATION >= 1")
        parsed.append(Disturbance(kind, start_step, steps))
    parsed.sort(key=lambda d: d.start)
    for a, b in zip(parsed, parsed[1:], strict=False):
        if b.start < a.start + a.duration:
            raise DisturbanceError(f"disturbances {a} and {b} overlap: one hand at a time")
    return tuple(parsed)


class PartnerHand:
    """The partner's grip on a body: a spring-damper toward the hand, which takes hold moving with
    the body and, within `CATCH_TIME`, settles to `speed` toward `target` (or to rest, without one),
    stopping there. Called at every physics step as a `DualArmWorld.push` wrench; `peak` is the
    largest grip force since the last `take_peak`."""

    def __init__(
        self,
        body_id: int,
        pos: np.ndarray,
        mat: np.ndarray,
        velocity: np.ndarray,
        target: np.ndarray | None,
        speed: float,
        dt: float,
    ) -> None:
        self.body_id, self.dt, self.speed = body_id, dt, speed
        self.hand, self.mat = np.array(pos, dtype=np.float64), np.array(mat, dtype=np.float64)
        self.hand_velocity = np.array(velocity, dtype=np.float64)
        self.target = None if target is None else np.asarray(target, dtype=np.float64)
        self.peak = 0.0

    def _move_hand(self) -> None:
        wanted = np.zeros(3)
        if self.target is not None:
            gap = self.target - self.hand
            distance = np.linalg.norm(gap)
            # toward the target, slowing over the last centimetre so it comes to rest there
            wanted = gap / max(distance, 1e-9) * self.speed * min(1.0, distance / 0.01)
        self.hand_velocity += (wanted - self.hand_velocity) * min(1.0, self.dt / CATCH_TIME)
        self.hand += self.hand_velocity * self.dt

    def __call__(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        self._move_hand()
        wrench = spring_wrench(
            model,
            data,
            self.body_id,
            self.hand,
            self.mat,
            GRIP_STIFFNESS,
            GRIP_DAMPING,
            GRIP_REACH,
            self.hand_velocity,
        )
        self.peak = max(self.peak, float(np.linalg.norm(wrench[:3])))
        return wrench

    def take_peak(self) -> float:
        peak, self.peak = self.peak, 0.0
        return peak


def grasp_slip_force(
    env, direction: np.ndarray, seed: int = 1, step: float = 2.0, limit: float = 100.0
) -> float:
    """The force (N) at which the bracket slips 3 mm in the fingers, pushed along `direction` with a
    force rising by `step` every half second while the arms hold their start joints (the
    measurement behind `SAFE_FORCE`); `limit` if it never slips."""
    world = env.world
    env.reset(seed)
    hold = np.concatenate([world.start_joints, [1.0, 1.0]])
    direction = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)

    def shift() -> float:
        held = world.held_poses()
        return max(np.linalg.norm(held[a][0] - world.grasp[a][0]) for a in world.grasp)

    force = 0.0
    try:
        while force < limit:
            force += step
            push = np.concatenate([force * direction, np.zeros(3)])
            world.push("probe", world.bracket_body, lambda model, data, push=push: push)
            for _ in range(10):
                world.act(hold[:12], hold[12:])
            if shift() > 0.003:
                return force
        return limit
    finally:
        world.push("probe", world.bracket_body, None)


def bracket_stiffness(env, direction: np.ndarray, seed: int = 1, force: float = 10.0) -> float:
    """The arms' stiffness at the bracket along `direction` (N/m): a constant `force` pushes the held
    bracket for 1.5 s while the arms hold their start joints; force over displacement."""
    world = env.world
    env.reset(seed)
    hold = np.concatenate([world.start_joints, [1.0, 1.0]])
    direction = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    for _ in range(5):
        world.act(hold[:12], hold[12:])
    before = world.bracket_pose()[0]
    push = np.concatenate([force * direction, np.zeros(3)])
    world.push("probe", world.bracket_body, lambda model, data: push)
    try:
        for _ in range(30):
            world.act(hold[:12], hold[12:])
    finally:
        world.push("probe", world.bracket_body, None)
    return force / abs((world.bracket_pose()[0] - before) @ direction)
