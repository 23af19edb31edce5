"""Descriptions that differ from what an episode did in one aspect (the research's Fig. 6.5): the
poured quantity, the bowl's shape, which cup was picked, and the action (pick vs pour).

For each aspect that applies to an episode, a matching sentence and, for quantity, shape and
picking, the same sentence with the aspect's word swapped for the other value's synonym (same
template, same other words): they score a reward model on what it must tell apart, not on
sentences that differ everywhere. For the action the two sentences are a pick and a pour of the
same scene.
"""

from __future__ import annotations

import re
import zlib
from typing import Any

import numpy as np

from .language import AMOUNTS, pick_instruction, pour_instruction, synonyms, unique_features
from .objects import BY_NAME, CUPS, ObjectKind

ASPECTS = ("quantity", "shape", "picking", "action")


def counterfactual_descriptions(record: dict[str, Any], words: str = "train") -> dict[str, tuple[str, str]]:
    """{aspect: (matching, non-matching)} for one recorded episode's metadata (`subtask`,
    `objects`, `target`, `cup`, `amount`, `seed`): quantity and shape for a pour, picking for a
    pick, action for both."""
    scene = [BY_NAME[name] for name in record["objects"]]
    target = BY_NAME[record["target"]]
    base_seed = int(record["seed"])

    def rng(aspect: str) -> np.random.Generator:
        return np.random.default_rng([base_seed, zlib.crc32(aspect.encode())])

    if record["subtask"] == "pick":
        other_cup = _other_cup(target, scene, rng("picking cup"))
        with_other = scene if other_cup in scene else [*scene, other_cup]  # >1 cup: colour is spoken
        bowl = _any(scene, "bowl", rng("action bowl"))
        amount = str(rng("action amount").choice(list(AMOUNTS)))
        picking = pick_instruction(target, with_other, rng("picking"), words).text
        return {
            "picking": (picking, swap_word(picking, target.colour, other_cup.colour, words)),
            "action": (
                pick_instruction(target, scene, rng("action"), words).text,
                pour_instruction(bowl, amount, scene, rng("action"), words).text,
            ),
        }
    amount = record["amount"]
    other_amount = next(a for a in AMOUNTS if a != amount)
    other_shape = "square" if target.shape == "round" else "round"
    bowls = [o for o in scene if o.kind == "bowl"]
    # the target's own unique description plus its shape: the non-matching one names its twin
    features = {*unique_features(target, [b for b in bowls if b != target], rng("shape features")), "shape"}
    quantity = pour_instruction(target, amount, scene, rng("quantity"), words).text
    shape = pour_instruction(target, amount, scene, rng("shape"), words, features).text
    cup = BY_NAME[record["cup"]]
    return {
        "quantity": (quantity, swap_word(quantity, amount, other_amount, words)),
        "shape": (shape, swap_word(shape, target.shape, other_shape, words)),
        "action": (
            pour_instruction(target, amount, scene, rng("action"), words).text,
            pick_instruction(cup, scene, rng("action"), words).text,
        ),
    }


def scene_alternatives(record: dict[str, Any], rng: np.random.Generator, words: str = "train") -> list[str]:
    """The instructions an episode's scene could have had instead, each drawn afresh (template and
    synonyms): for a pick, a pick of each other cup; for a pour, a pour of the same amount into each
    other bowl and one of the other amount into the same bowl."""
    scene = [BY_NAME[name] for name in record["objects"]]
    target = BY_NAME[record["target"]]
    if record["subtask"] == "pick":
        return [pick_instruction(c, scene, rng, words).text for c in scene if c.kind == "cup" and c != target]
    amount = record["amount"]
    other_amount = next(a for a in AMOUNTS if a != amount)
    bowls = [b for b in scene if b.kind == "bowl" and b != target]
    return [pour_instruction(b, amount, scene, rng, words).text for b in bowls] + [
        pour_instruction(target, other_amount, scene, rng, words).text
    ]


def swap_word(text: str, word: str, other: str, words: str = "train") -> str:
    """`text` with the synonym of `word` it holds replaced by the synonym of `other` at the same
    index (longest synonym first, whole words); a ValueError when it holds none."""
    said, replacing = synonyms(word, words), synonyms(other, words)
    for index in sorted(range(len(said)), key=lambda i: -len(said[i])):
        pattern = rf"\b{re.escape(said[index])}\b"
        if re.search(pattern, text):
            return re.sub(pattern, replacing[index % len(replacing)], text, count=1)
    raise ValueError(f"{text!r} says none of {said}")


def _other_cup(cup: ObjectKind, scene: list[ObjectKind], rng: np.random.Generator) -> ObjectKind:
    """The scene's other cup when it has one (the research's distractor), else another colour's."""
    in_scene = [o for o in scene if o.kind == "cup" and o != cup]
    options = in_scene or [c for c in CUPS if c != cup]
    return options[int(rng.integers(len(options)))]


def _any(scene: list[ObjectKind], kind: str, rng: np.random.Generator) -> ObjectKind:
    options = [o for o in scene if o.kind == kind]
    return options[int(rng.integers(len(options)))]
