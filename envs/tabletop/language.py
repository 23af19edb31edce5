"""Tabletop instructions: templates, the research's synonyms and test words, and its description rules.

A cup is named by colour only when the scene holds more than one cup; a bowl by the minimal set of
features (colour, size, shape) that makes it unique among the scene's bowls, ties broken at random,
spoken as "size shape colour bowl". Training instructions use the training synonyms; with
`words="test"` every word that has a test synonym (../shared/reference/tabletop_language.md) uses
it instead, so evaluation sentences hold words no training sentence had. With `words="free_form"`
the sentence is one of the free-form phrasings in dataset_cards/tabletop_free_form.txt (written the
way a person would say it, not from these templates), its object reference spoken with plain words.
Deterministic from the generator it is given.
"""

from __future__ import annotations

import functools
import importlib.resources
import itertools
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .objects import ObjectKind

FEATURES = ("colour", "size", "shape")  # the order a bowl's description speaks them: size shape colour
SPOKEN_ORDER = ("size", "shape", "colour")
WORD_SETS = ("train", "test", "free_form")
AMOUNTS = {"little": 110.0, "everything": 180.0}  # wrist rotation (deg) of the research's pour

TRAIN = {
    "round": ["round", "curved"],
    "square": ["square", "rectangular"],
    "small": ["small", "tiny", "smallest", "petite", "meager"],
    "large": ["large", "largest", "big", "biggest", "giant", "grand"],
    "red": ["red", "ruby", "cardinal", "crimson", "maroon", "carmine"],
    "green": ["green", "olive", "jade"],
    "blue": ["blue", "azure", "cobalt", "indigo"],
    "yellow": ["yellow", "amber", "bisque", "blond", "gold", "golden"],
    "pink": ["pink", "salmon", "rose"],
    "cup": ["cup", "container", "grail", "stein"],
    "bowl": ["bowl", "basin", "dish", "pot"],
    "pick": ["pick up", "gather", "take up", "grasp", "elevate", "lift", "raise", "lift up", "grab"],
    "pour": ["pour", "spill", "fill"],
    "little": ["a little", "some", "a small amount"],
    "everything": ["everything", "all of it", "a lot"],
}
# never in training; the research has none for the nouns, so test sentences keep those
TEST = {
    "round": ["circular"],
    "square": ["quadrilateral"],
    "small": ["little"],
    "large": ["huge"],
    "red": ["scarlet"],
    "green": ["emerald"],
    "blue": ["beryl"],
    "yellow": ["lemon"],
    "pink": ["rosy"],
    "pick": ["collect"],
    "pour": ["transfer"],
    "little": ["a bit"],
    "everything": ["all"],
}
PARTICLES = ("up",)  # "pick up the cup" may become "pick the cup up"

PICK_TEMPLATES = (
    "<pick> the <cup>",
    "please <pick> the <cup>",
    "<pick> the <cup> from the table",
    "i want you to <pick> the <cup>",
    "go ahead and <pick> the <cup>",
    "could you <pick> the <cup>",
)
POUR_TEMPLATES = (
    "<pour> <amount> into the <bowl>",
    "<pour> <amount> in the <bowl>",
    "now <pour> <amount> into the <bowl>",
    "<pour> <amount> from the cup into the <bowl>",
    "i want you to <pour> <amount> into the <bowl>",
    "please <pour> <amount> into the <bowl>",
)


FREE_FORM = "tabletop_free_form.txt"  # in mmhub.dataset_cards


class InstructionError(ValueError):
    """An instruction the generator cannot fill (its target is not in the scene, a bad amount...)."""


@dataclass(frozen=True)
class Instruction:
    text: str
    subtask: str  # "pick" or "pour"
    features: tuple[str, ...]  # which of colour / size / shape the sentence names for its target
    template: int  # index into PICK_TEMPLATES / POUR_TEMPLATES, or the free-form sentences of its key


def synonyms(word: str, words: str) -> list[str]:
    """The words that may say `word`: its training synonyms, its test word, or (free-form) the plain
    word itself, the first training synonym."""
    if words not in WORD_SETS:
        raise InstructionError(f"unknown word set {words!r}; choose from {WORD_SETS}")
    if words == "free_form":
        return TRAIN[word][:1]
    return TEST.get(word, TRAIN[word]) if words == "test" else TRAIN[word]


@functools.cache
def free_form_sentences() -> dict[str, list[str]]:
    """The free-form phrasings by key ("pick", "pour little", "pour everything"), in file order."""
    text = (importlib.resources.files("mmhub.dataset_cards") / FREE_FORM).read_text()
    sentences: dict[str, list[str]] = {"pick": [], **{f"pour {a}": [] for a in AMOUNTS}}
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        key, _, sentence = line.partition(":")
        if key not in sentences or not re.search(r"\{(cup|bowl)(=\w+)?\}", sentence):
            raise InstructionError(
                f"{FREE_FORM}, line {number}: expected '<key>: sentence with {{cup}} "
                f"or {{bowl}}' with key one of {tuple(sentences)}, got {line!r}"
            )
        sentences[key].append(sentence.strip())
    return sentences


def _free_form(key: str, slot: str, noun: str, rng: np.random.Generator) -> tuple[str, int]:
    """A free-form sentence for `key` with its {slot} reference spoken as `noun` (the features and
    the plain noun, or the line's own noun after '='); and its index in the file's list."""
    options = free_form_sentences()[key]
    index = int(rng.integers(len(options)))
    features, _, plain = noun.rpartition(" ")

    def reference(match: re.Match) -> str:
        return " ".join(filter(None, [features, match.group(1) or plain]))

    return re.sub(rf"\{{{slot}(?:=(\w+))?\}}", reference, options[index]), index


def unique_features(
    target: ObjectKind, others: Sequence[ObjectKind], rng: np.random.Generator
) -> tuple[str, ...]:
    """The smallest set of the target's features that no other object shares, a random one of the
    smallest sets when several tie (the research's rule)."""
    for count in range(len(FEATURES) + 1):
        unique = [
            combo
            for combo in itertools.combinations(FEATURES, count)
            if not any(all(getattr(o, f) == getattr(target, f) for f in combo) for o in others)
        ]
        if unique:
            return unique[int(rng.integers(len(unique)))]
    raise InstructionError(
        f"{target.name} cannot be told apart from the other objects {[o.name for o in others]}"
    )


def describe_cup(cup: ObjectKind, cups: Sequence[ObjectKind], rng: np.random.Generator, words: str):
    """("[colour] cup-noun", features): colour only when the scene holds more than one cup."""
    features = ("colour",) if len(cups) > 1 else ()
    parts = [_choice(synonyms(cup.colour, words), rng)] if features else []
    return " ".join([*parts, _choice(synonyms("cup", words), rng)]), features


def describe_bowl(
    bowl: ObjectKind,
    bowls: Sequence[ObjectKind],
    rng: np.random.Generator,
    words: str,
    features: Sequence[str] | None = None,
):
    """("[size] [shape] [colour] bowl-noun", features): the minimal unique features, or the
    `features` given (a counterfactual description names what it is told to)."""
    if features is None:
        features = unique_features(bowl, [b for b in bowls if b != bowl], rng)
    parts = [_choice(synonyms(getattr(bowl, f), words), rng) for f in SPOKEN_ORDER if f in features]
    return " ".join([*parts, _choice(synonyms("bowl", words), rng)]), tuple(
        f for f in FEATURES if f in features
    )


def pick_instruction(
    cup: ObjectKind, scene: Sequence[ObjectKind], rng: np.random.Generator, words: str = "train"
) -> Instruction:
    cups = [o for o in scene if o.kind == "cup"]
    if cup not in cups:
        raise InstructionError(
            f"cannot ask to pick the {cup.name}: the scene's cups are {[c.name for c in cups]}"
        )
    if words == "free_form":
        noun, features = describe_cup(cup, cups, rng, words)
        text, index = _free_form("pick", "cup", noun, rng)
        return Instruction(_clean(text), "pick", features, index)
    template = int(rng.integers(len(PICK_TEMPLATES)))
    noun, features = describe_cup(cup, cups, rng, words)
    verb = _choice(synonyms("pick", words), rng)
    text = PICK_TEMPLATES[template].replace("<cup>", noun)
    head, _, particle = verb.partition(" ")
    if particle in PARTICLES and rng.random() < 0.5:  # "pick the red cup up"
        text = text.replace("<pick> the " + noun, f"{head} the {noun} {particle}")
    return Instruction(_clean(text.replace("<pick>", verb)), "pick", features, template)


def pour_instruction(
    bowl: ObjectKind,
    amount: str,
    scene: Sequence[ObjectKind],
    rng: np.random.Generator,
    words: str = "train",
    features: Sequence[str] | None = None,
) -> Instruction:
    bowls = [o for o in scene if o.kind == "bowl"]
    if bowl not in bowls:
        raise InstructionError(f"cannot ask to pour into the {bowl.name}: it is not in the scene")
    if amount not in AMOUNTS:
        raise InstructionError(f"unknown amount {amount!r}; choose from {tuple(AMOUNTS)}")
    if words == "free_form":
        noun, features = describe_bowl(bowl, bowls, rng, words, features)
        text, index = _free_form(f"pour {amount}", "bowl", noun, rng)
        return Instruction(_clean(text), "pour", features, index)
    template = int(rng.integers(len(POUR_TEMPLATES)))
    noun, features = describe_bowl(bowl, bowls, rng, words, features)
    text = (
        POUR_TEMPLATES[template]
        .replace("<bowl>", noun)
        .replace("<pour>", _choice(synonyms("pour", words), rng))
        .replace("<amount>", _choice(synonyms(amount, words), rng))
    )
    return Instruction(_clean(text), "pour", features, template)


def readable_matches(
    instruction: Instruction,
    target: ObjectKind,
    scene: Sequence[ObjectKind],
    unknown: Sequence[str],
    words: str,
) -> list[ObjectKind]:
    """The scene's objects of the target's kind that the instruction's readable words leave
    possible: a feature spoken with a word outside the reader's vocabulary (`unknown`) says
    nothing, so every object that agrees with the target on the other features stays. A reader to
    whom an unknown word means nothing can at best guess among them (one trained on sentences with
    unknown words may have learned what they tend to name)."""
    unread = set(unknown)

    def readable(feature: str) -> bool:
        options = synonyms(getattr(target, feature), words)
        spoken = [s for s in options if re.search(rf"\b{re.escape(s)}\b", instruction.text)]
        return not any(unread & set(s.split()) for s in spoken)

    features = [f for f in instruction.features if readable(f)]
    same = [o for o in scene if o.kind == target.kind]
    return [o for o in same if all(getattr(o, f) == getattr(target, f) for f in features)]


def amount_in(text: str) -> str | None:
    """The amount a pour instruction asks for, read back from its words (either word set), or None.
    Whole words only: "all" is in "small", "a little" is not "the little bowl"."""
    for amount in AMOUNTS:
        for phrase in TRAIN[amount] + TEST[amount]:
            if re.search(rf"\b{re.escape(phrase)}\b", text.lower()):
                return amount
    return None


def feature_label(features: Sequence[str]) -> str:
    """The research's column names for the features a description used: None, C, S, F, C+S, ..."""
    letters = {"colour": "C", "size": "S", "shape": "F"}
    return "+".join(letters[f] for f in FEATURES if f in features) or "None"


def _choice(options: Sequence[str], rng: np.random.Generator) -> str:
    return options[int(rng.integers(len(options)))]


def _clean(text: str) -> str:
    return re.sub(r"\s+", " ", text).strip().lower()
