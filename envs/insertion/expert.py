"""Scripted human demonstrators of the insertion, in the research's two teaching modalities.

Both follow the same plan (carry the bracket over the pegs through a via point, lower it, seat it,
release) with per-demo variability: speeds, path, aim error, hand tremor. The plan picks
where the bracket should go; the modality decides how the robots are made to go there:

- `TeleopExpert`: a space-mouse-like 6-DoF velocity command on the bracket, relayed to both arms.
  The operator watches the wrist wrenches: a grommet resting on a peg top pushes up, and the
  operator backs off, re-centres and lowers again.
- `KinestheticExpert`: the demonstrator's hand pushes the bracket (an external wrench on it) and
  the arms follow in admittance mode, moving along the force their wrist sensors feel. The recorded
  wrenches are then the demonstrator's push, not contact: useless for learning, as in the research.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common.world import GRIPPER_CLOSED, GRIPPER_OPEN
from .scene import PEG_CENTRE, PEG_HEIGHT
from .world import SEATED_HEIGHT, BracketRelay, InsertionWorld, spring

HOVER_BASE = SEATED_HEIGHT + PEG_HEIGHT  # bracket centre with the plate's underside at the peg tops
CONTACT_FORCE = 2.5  # N of upward force on the sensors that the operator reads as "stuck on a peg"
MAX_ATTEMPTS = 5
RELEASE_STEPS = 10  # the Robotiq fingers open fully in about 10 control steps


@dataclass
class Style:
    """One demonstrator's manner for one demonstration."""

    speed: float  # m/s while carrying
    descend_speed: float  # m/s while lowering
    hover: float  # m of clearance above the peg tops before lowering
    via: np.ndarray  # offset of the via point from the straight path (m)
    aim_error: np.ndarray  # xy misalignment of the first approach (m)
    tremor: float  # m/s of hand jitter
    pause: int  # steps of hesitation before lowering

    @classmethod
    def sample(cls, rng: np.random.Generator, modality: str) -> Style:
        fast = modality == "kinesthetic"  # hand guiding is quicker than a space mouse (research: 114 vs 292)
        sloppy = rng.random() < 0.5  # half the demos miss the holes at first and must correct
        angle = rng.uniform(0, 2 * np.pi)
        miss = rng.uniform(0.004, 0.008) if sloppy else rng.uniform(0.0, 0.0015)
        return cls(
            speed=rng.uniform(0.05, 0.08) if fast else rng.uniform(0.025, 0.045),
            descend_speed=rng.uniform(0.025, 0.035) if fast else rng.uniform(0.01, 0.02),
            hover=rng.uniform(0.008, 0.02),
            via=np.array([0.0, rng.uniform(-0.03, 0.03), rng.uniform(0.0, 0.025)]),
            aim_error=miss * np.array([np.cos(angle), np.sin(angle)]),
            tremor=rng.uniform(0.002, 0.005),
            pause=int(rng.integers(0, 8)),
        )


class Plan:
    """Where the demonstrator wants the bracket next: a sequence of goals with re-tries."""

    def __init__(self, style: Style, start: np.ndarray, rng: np.random.Generator) -> None:
        self.style, self.rng = style, rng
        self.aim = style.aim_error.copy()
        self.stage = "via"
        self.attempts = 1
        self.start = start.copy()
        self.waited = 0

    def hover_point(self) -> np.ndarray:
        return np.array([*(PEG_CENTRE + self.aim), HOVER_BASE + self.style.hover])

    def goal(self) -> np.ndarray:
        if self.stage == "via":
            return (self.start + self.hover_point()) / 2 + self.style.via
        if self.stage == "backoff":
            return self.backoff_point
        return self.hover_point()

    def retry(self, pos: np.ndarray) -> None:
        """Stuck on a peg top: lift off, look again (smaller error), approach again."""
        self.attempts += 1
        self.aim = self.aim * self.rng.uniform(0.0, 0.25)
        self.backoff_point = pos + np.array([0, 0, 0.015])
        self.stage = "backoff"

    def advance(self, pos: np.ndarray) -> None:
        """Move on once the current goal is reached."""
        if self.stage in ("via", "backoff", "hover") and np.linalg.norm(self.goal() - pos) < 0.004:
            self.stage = {"via": "hover", "backoff": "hover", "hover": "wait"}[self.stage]
        elif self.stage == "wait":
            self.waited += 1
            if self.waited > self.style.pause:
                self.stage, self.waited = "lower", 0


class Demonstrator:
    """Drives the world through the plan; subclasses say how a desired velocity moves the robots."""

    max_steps = 900

    def __init__(self, world: InsertionWorld, rng: np.random.Generator, modality: str) -> None:
        self.world, self.rng = world, rng
        self.style = Style.sample(rng, modality)
        self.relay = BracketRelay(world)
        pos, _ = world.bracket_pose()
        self.plan = Plan(self.style, pos, rng)
        self.jitter = np.zeros(3)
        self.grippers = np.full(2, GRIPPER_CLOSED)
        self.release_steps = 0
        self.stalled = 0
        self.last_height = pos[2]

    def desired_velocity(self, pos: np.ndarray) -> np.ndarray:
        """The velocity a person would steer with: toward the goal, slowing near it, trembling."""
        self.jitter += -0.2 * self.jitter + self.rng.normal(0, self.style.tremor * 0.6, 3)
        if self.plan.stage == "lower":
            xy_error = np.array([*(PEG_CENTRE + self.plan.aim), 0.0]) - pos
            velocity = 2.0 * xy_error * np.array([1, 1, 0]) + np.array([0, 0, -self.style.descend_speed])
            return velocity + self.jitter * 0.3
        if self.plan.stage == "wait":
            return self.jitter * 0.3
        error = self.plan.goal() - pos
        distance = np.linalg.norm(error)
        speed = self.style.speed * min(1.0, distance / 0.02)
        return error / max(distance, 1e-9) * speed + self.jitter

    def stuck(self, pos: np.ndarray) -> bool:
        """Does the demonstrator think the bracket sits on a peg top? (modality-specific cue)"""
        raise NotImplementedError

    def move(self, velocity: np.ndarray) -> np.ndarray:
        """Make the robots move the bracket at `velocity`; returns the arms' joint targets."""
        raise NotImplementedError

    def let_go(self) -> None:
        """The demonstrator's part of releasing (the robots open their grippers)."""

    def step(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The next command (12 joint targets, 2 gripper commands), or None when done."""
        pos, _ = self.world.bracket_pose()
        plan = self.plan
        if plan.stage == "lower":
            if pos[2] < SEATED_HEIGHT + 0.003:
                plan.stage = "release"
                self.let_go()
            elif self.stuck(pos) and plan.attempts < MAX_ATTEMPTS:
                plan.retry(pos)
                self.stalled = 0
        else:
            plan.advance(pos)
        if plan.stage == "release":
            # hold still while the fingers open; the demonstration ends with the bracket let go,
            # so a policy that releases near the end of its phase (BIP: 0.96) matches it
            self.grippers[:] = GRIPPER_OPEN
            self.release_steps += 1
            if self.release_steps > RELEASE_STEPS:
                return None
            return self.relay.command(self.relay.pos, self.relay.mat), self.grippers.copy()
        return self.move(self.desired_velocity(pos)), self.grippers.copy()


class TeleopExpert(Demonstrator):
    def __init__(self, world: InsertionWorld, rng: np.random.Generator) -> None:
        super().__init__(world, rng, "teleop")
        self.twist_jitter = 0.0

    def stuck(self, pos: np.ndarray) -> bool:
        wrench = self.world.wrench_world()
        upward = -(wrench[2] + wrench[8])  # the sensors feel the bracket pushed up into the fingers
        return upward > CONTACT_FORCE and pos[2] > SEATED_HEIGHT + 0.01

    def move(self, velocity: np.ndarray) -> np.ndarray:
        dt = self.world.control_timestep
        _, mat = self.world.bracket_pose()
        yaw = np.arctan2(mat[1, 0], mat[0, 0])
        # the knob also twists a little; the operator keeps the bracket square to the pegs
        self.twist_jitter += -0.2 * self.twist_jitter + self.rng.normal(0, 0.004)
        rate = -1.5 * yaw + self.twist_jitter
        c, s = np.cos(rate * dt), np.sin(rate * dt)
        twist = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        return self.relay.command(self.relay.pos + velocity * dt, _orthonormal(twist @ self.relay.mat))


class KinestheticExpert(Demonstrator):
    """Hand on the bracket, arms in admittance mode: command velocity = sensed force / damping."""

    hand_stiffness = 400.0  # N/m between the hand and the bracket
    admittance_damping = 400.0  # N per m/s: a 12 N push moves the bracket at 3 cm/s

    def __init__(self, world: InsertionWorld, rng: np.random.Generator) -> None:
        super().__init__(world, rng, "kinesthetic")
        pos, mat = world.bracket_pose()
        self.hand = pos.copy()
        self.level = mat
        self.hand_force = np.zeros(3)
        world.push("hand", world.bracket_body, self._hand_wrench)

    def _hand_wrench(self, model, data) -> np.ndarray:
        body = self.world.bracket_body
        return spring(body, self.hand, self.level, self.hand_stiffness, 20.0)(model, data)

    def stuck(self, pos: np.ndarray) -> bool:
        # the person sees the bracket stop going down while pushing on it
        self.stalled = self.stalled + 1 if self.last_height - pos[2] < 0.0005 else 0
        self.last_height = pos[2]
        return self.stalled > 6 and pos[2] > SEATED_HEIGHT + 0.01

    def move(self, velocity: np.ndarray) -> np.ndarray:
        dt = self.world.control_timestep
        pos, _ = self.world.bracket_pose()
        # the hand leads the bracket by as far as it takes to push it at the desired speed
        self.hand = pos + velocity * self.admittance_damping / self.hand_stiffness
        wrench = self.world.wrench_world()
        sensed = -(wrench[:3] + wrench[6:9])  # force the bracket exerts on the arms, world frame
        return self.relay.command(self.relay.pos + sensed / self.admittance_damping * dt, self.relay.mat)

    def let_go(self) -> None:
        self.world.push("hand", self.world.bracket_body, None)


def _orthonormal(mat: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(mat)
    return u @ vt


EXPERTS = {"teleop": TeleopExpert, "kinesthetic": KinestheticExpert}
