"""Sarsa(lambda) with tile coding (Sutton & Barto, ch. 10.1 and 12.7) on gymnasium's MountainCar-v0,
trained on a reward given per step: the environment's own (-1 per step until the goal) or a learned
one. Replacing traces, gamma 1, greedy with optimistic zero-initialised values, as the book's
Mountain Car example, but with a step size that decays over the training episodes; the
environment's 200-step limit truncates episodes (and is bootstrapped)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

POSITION, VELOCITY = (-1.2, 0.6), (-0.07, 0.07)  # MountainCar-v0's observation bounds


class TileCoder:
    """`tilings` grids of `tiles` x `tiles` over (position, velocity), each shifted by a fraction of
    a tile with the asymmetric (1, 3) offsets the book recommends; one active tile per tiling."""

    def __init__(self, tilings: int = 8, tiles: int = 8) -> None:
        self.tilings, self.tiles = tilings, tiles
        self.low = np.array([POSITION[0], VELOCITY[0]])
        self.width = (np.array([POSITION[1], VELOCITY[1]]) - self.low) / tiles
        self.offsets = np.array([[1, 3]]) * np.arange(tilings)[:, None] / tilings  # (tilings, 2) in tiles
        self.size = tilings * (tiles + 1) ** 2

    def __call__(self, state: np.ndarray) -> np.ndarray:
        """The `tilings` active feature indices of a state."""
        cells = np.floor((np.asarray(state) - self.low) / self.width + self.offsets).astype(int)
        cells = np.clip(cells, 0, self.tiles)
        return np.arange(self.tilings) * (self.tiles + 1) ** 2 + cells[:, 0] * (self.tiles + 1) + cells[:, 1]


@dataclass
class SarsaLambda:
    """Linear action values over tile-coded states, one weight vector per action."""

    actions: int = 3
    tilings: int = 8
    tiles: int = 8
    alpha: float = 0.5  # divided by the number of tilings (one step size per active tile)
    # the step size of training episode i is alpha * halving / (halving + i); 0 keeps it constant.
    # A constant step size keeps the greedy policy moving (in scripts/eval_reward.py one agent in
    # five ended at 99% test success on either reward); halving 50 was chosen on its tuning seeds,
    # where it brought 10 agents of 10 to 100%
    halving: float = 50.0
    lam: float = 0.9
    gamma: float = 1.0
    epsilon: float = 0.0
    seed: int = 0
    coder: TileCoder = field(init=False)

    def __post_init__(self) -> None:
        self.coder = TileCoder(self.tilings, self.tiles)
        self.weights = np.zeros((self.actions, self.coder.size))
        self.rng = np.random.default_rng(self.seed)
        self.learned_episodes = 0

    def values(self, state: np.ndarray) -> np.ndarray:
        return self.weights[:, self.coder(state)].sum(1)

    def act(self, state: np.ndarray, explore: bool = True) -> int:
        if explore and self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.actions))
        values = self.values(state)
        return int(self.rng.choice(np.flatnonzero(values == values.max())))  # ties broken at random

    def episode(self, env, reward: Callable | None, seed: int, learn: bool = True) -> dict[str, float]:
        """One episode from `env.reset(seed)`; with `learn`, Sarsa(lambda) updates along it. `reward`
        (None: the environment's) is a `StepReward`. Returns the environment's return, the return
        the agent was trained on, the length, and whether it reached the goal."""
        state, _ = env.reset(seed=seed)
        if reward is not None:
            reward.reset(state)
        traces = np.zeros_like(self.weights)
        step = self.alpha / self.tilings
        if learn:
            step *= self.halving / (self.halving + self.learned_episodes) if self.halving else 1.0
            self.learned_episodes += 1
        action = self.act(state, explore=learn)
        env_return, trained_return, steps, reached = 0.0, 0.0, 0, False
        while True:
            next_state, env_reward, terminated, truncated, _ = env.step(action)
            r = float(env_reward) if reward is None else reward.step(state, action, next_state)
            env_return, trained_return, steps = env_return + env_reward, trained_return + r, steps + 1
            reached = reached or bool(terminated)
            next_action = self.act(next_state, explore=learn)
            if learn:
                active = self.coder(state)
                target = r if terminated else r + self.gamma * self.values(next_state)[next_action]
                error = target - self.values(state)[action]
                traces *= self.gamma * self.lam
                traces[:, active] = 0.0  # replacing traces: clear the other actions of this state
                traces[action, active] = 1.0
                self.weights += step * error * traces
            if terminated or truncated:
                break
            state, action = next_state, next_action
        return {"env_return": env_return, "return": trained_return, "length": steps, "reached": reached}


class StepReward:
    """A reward given per step from the trajectory so far (subclasses: a learned reward model)."""

    def reset(self, state: np.ndarray) -> None:  # noqa: B027 - stateless rewards need nothing
        pass

    def step(self, state: np.ndarray, action: int, next_state: np.ndarray) -> float:
        raise NotImplementedError


def train_agent(
    make_env: Callable,
    reward: StepReward | None,
    episodes: int,
    seed: int,
    progress: Callable | None = None,
    **agent_options: float,
) -> tuple[SarsaLambda, list[dict[str, float]]]:
    """Train a fresh agent for `episodes` episodes (reset seeds seed, seed + 1, ...); the curve is
    one record per episode."""
    agent = SarsaLambda(seed=seed, **agent_options)
    env = make_env()
    curve = []
    for i in range(episodes):
        curve.append(agent.episode(env, reward, seed=seed + i))
        if progress is not None:
            progress(curve[-1])
    env.close()
    return agent, curve


def success_rate(agent: SarsaLambda, make_env: Callable, episodes: int, seed: int) -> float:
    """The share of `episodes` greedy episodes (no learning) that reach the goal."""
    env = make_env()
    reached = [agent.episode(env, None, seed=seed + i, learn=False)["reached"] for i in range(episodes)]
    env.close()
    return float(np.mean(reached))
