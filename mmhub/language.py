"""Templated sentences with synonyms, as the research generated its descriptions."""

from __future__ import annotations

import re

import numpy as np

_SLOT = re.compile(r"\{([^{}]+)\}")


def fill_template(template: str, rng: np.random.Generator) -> str:
    """Replace every `{a|b|c}` slot with one of its alternatives, chosen by `rng`."""

    def choose(match: re.Match) -> str:
        options = match.group(1).split("|")
        return options[int(rng.integers(len(options)))]

    sentence = _SLOT.sub(choose, template)
    return re.sub(r"\s+", " ", sentence).strip()


def describe(templates: list[str], rng: np.random.Generator) -> str:
    """One sentence from a random template of `templates`."""
    return fill_template(templates[int(rng.integers(len(templates)))], rng)


INSTRUCTION_STREAM = 7  # instructions draw from their own stream of the episode seed


def instruction_rng(seed: int) -> np.random.Generator:
    """The generator an episode's instruction is drawn from: deterministic from the episode seed and
    independent of the simulation's and the expert's draws, so a reset and a recording agree."""
    return np.random.default_rng([seed, INSTRUCTION_STREAM])
