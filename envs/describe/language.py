"""Descriptions of what the robots did, and the inverse parser the research scored them with.

An episode's description states six features (the research's Chapter 5): the action, the agent
(which robot acted), the direction (where on the table it acted), the object, its colour and, for
a pour, the quantity. A pour names two objects, the poured one and the bowl it went into, so it
also has `target` and `target_colour`. Five templates per task say them, each slot filled with a
random synonym of the feature's value; `parse` reads a sentence back to its task, template and
features. Generation and parsing share one table of templates and synonyms, so every sentence the
generator can make parses back to what it was made from (tested for every template and synonym),
and a captioner's sentence is scored feature by feature with synonyms understood.

Pure data and text, no simulator: the suite, the captioner and its evaluation all read it.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

TASKS = ("pick", "pour", "exchange", "open", "twist")
HELD_OUT = {"exchange": "glass", "pour": "jar"}  # task -> its object only the generalization test has

# the features a task's descriptions state (slot names; `target*` is a pour's bowl)
TASK_FEATURES = {
    "pick": ("action", "agent", "direction", "object", "colour"),
    "pour": ("action", "agent", "direction", "object", "colour", "target", "target_colour", "quantity"),
    "exchange": ("action", "agent", "object", "colour"),
    "open": ("action", "agent", "direction", "object"),
    "twist": ("action", "agent", "object", "colour"),
}
# the research's Table 5.1 columns; a pour's bowl counts as one more object and colour
FEATURE_COLUMNS = {
    "action": ("action",),
    "agent": ("agent",),
    "direction": ("direction",),
    "object": ("object", "target"),
    "colour": ("colour", "target_colour"),
    "quantity": ("quantity",),
}

# canonical value -> the phrases that may say it; within one slot no phrase says two values
SYNONYMS: dict[str, dict[str, tuple[str, ...]]] = {
    "action": {
        "pick": ("picked up", "lifted", "grabbed", "raised", "collected"),
        "pour": ("poured", "emptied", "tipped"),
        "exchange": ("handed", "passed", "transferred"),
        "open": ("opened", "uncovered", "pulled open"),
        "twist": ("unscrewed", "twisted open", "screwed open"),
    },
    "agent": {
        "left": ("left robot", "left arm", "robot on the left"),
        "right": ("right robot", "right arm", "robot on the right"),
    },
    "direction": {
        "left": ("left side of the table", "left of the table", "left half of the table"),
        "middle": ("middle of the table", "centre of the table", "center of the table"),
        "right": ("right side of the table", "right of the table", "right half of the table"),
    },
    "colour": {
        "red": ("red", "crimson", "scarlet"),
        "green": ("green", "olive", "jade"),
        "blue": ("blue", "azure", "navy"),
        "yellow": ("yellow", "golden", "amber"),
        "pink": ("pink", "rose", "salmon"),
        "orange": ("orange", "tangerine", "apricot"),
    },
    "object": {
        "cup": ("cup", "beaker"),
        "mug": ("mug", "coffee mug"),
        "glass": ("glass", "tumbler"),
        "jar": ("jar", "pot with a lid"),
        "bottle": ("bottle", "flask"),
        "can": ("can", "tin"),
        "box": ("box", "block"),
        "round bowl": ("round bowl", "circular bowl"),
        "square bowl": ("square bowl", "rectangular bowl"),
        "saucepan": ("saucepan", "pan", "cooking pot"),
    },
    "quantity": {
        "little": ("partially", "slightly", "halfway"),
        "everything": ("completely", "fully", "entirely"),
    },
}
COLOURS = tuple(SYNONYMS["colour"])  # six, as the research's
OBJECTS = tuple(SYNONYMS["object"])  # ten, the saucepan in one colour only
SLOT_SYNONYMS = {"target": "object", "target_colour": "colour"}  # slots that share another's words

TEMPLATES: dict[str, tuple[str, ...]] = {
    "pick": (
        "the <agent> <action> the <colour> <object> from the <direction>",
        "the <colour> <object> on the <direction> was <action> by the <agent>",
        "using the <agent> the robot <action> the <colour> <object> from the <direction>",
        "from the <direction> the <agent> <action> the <colour> <object>",
        "the <agent> reached to the <direction> and <action> the <colour> <object>",
    ),
    "pour": (
        "the <agent> <action> the <colour> <object> <quantity> into the <target_colour> <target> on the "
        "<direction>",
        "the <colour> <object> was <action> <quantity> into the <target_colour> <target> on the "
        "<direction> by the <agent>",
        "holding the <colour> <object> the <agent> <action> it <quantity> into the <target_colour> <target> "
        "on the <direction>",
        "the <agent> <quantity> <action> the <colour> <object> into the <target_colour> <target> on the "
        "<direction>",
        "into the <target_colour> <target> on the <direction> the <agent> <action> the <colour> <object> "
        "<quantity>",
    ),
    "exchange": (
        "the <agent> <action> the <colour> <object> to the other robot",
        "the <colour> <object> was <action> to the other robot by the <agent>",
        "the <agent> <action> the <colour> <object> over to the other robot",
        "holding the <colour> <object> the <agent> <action> it to its partner",
        "the <agent> <action> its <colour> <object> across to the other arm",
    ),
    "open": (
        "the <agent> <action> the <object> on the <direction>",
        "the <object> on the <direction> was <action> by the <agent>",
        "using the <agent> the robot <action> the <object> on the <direction>",
        "on the <direction> the <agent> <action> the <object>",
        "the <agent> reached for the <object> on the <direction> and <action> it",
    ),
    "twist": (
        "the <agent> <action> the lid of the <colour> <object>",
        "the lid of the <colour> <object> was <action> by the <agent>",
        "while the other robot held the <colour> <object> the <agent> <action> it",
        "the <agent> <action> the <colour> <object> held by the other robot",
        "with a twisting motion the <agent> <action> the <colour> <object>",
    ),
}
_SLOT = re.compile(r"<(\w+)>")


class DescriptionError(ValueError):
    """Features a description cannot state: an unknown task, object or colour, a missing feature."""


@dataclass(frozen=True)
class Description:
    text: str
    task: str
    template: int  # index into TEMPLATES[task]
    features: dict[str, str]  # slot -> canonical value, the task's TASK_FEATURES


def synonyms(slot: str) -> dict[str, tuple[str, ...]]:
    """Canonical value -> phrases for a template slot."""
    return SYNONYMS[SLOT_SYNONYMS.get(slot, slot)]


def vocabulary() -> list[str]:
    """Every word a description can say (templates and synonyms), sorted."""
    text = " ".join(_SLOT.sub(" ", t) for templates in TEMPLATES.values() for t in templates)
    phrases = [p for table in SYNONYMS.values() for options in table.values() for p in options]
    return sorted(set(text.split()) | {w for p in phrases for w in p.split()})


def describe(task: str, features: Mapping[str, str], rng: np.random.Generator) -> Description:
    """A random template of `task` with every slot said by a random synonym of its feature."""
    if task not in TASKS:
        raise DescriptionError(f"unknown task {task!r}; choose from {TASKS}")
    features = {**features, "action": task}
    missing = [f for f in TASK_FEATURES[task] if f not in features]
    if missing:
        raise DescriptionError(f"a {task} description needs {missing}; got {sorted(features)}")
    for slot in TASK_FEATURES[task]:
        if features[slot] not in synonyms(slot):
            raise DescriptionError(
                f"{slot} {features[slot]!r} is not one of {tuple(synonyms(slot))} (task {task})"
            )
    template = int(rng.integers(len(TEMPLATES[task])))
    phrases = {}
    for slot in TASK_FEATURES[task]:
        options = synonyms(slot)[features[slot]]
        phrases[slot] = options[int(rng.integers(len(options)))]
    return Description(render(task, template, phrases), task, template, {f: features[f] for f in phrases})


def render(task: str, template: int, phrases: Mapping[str, str]) -> str:
    """Template `template` of `task` with each <slot> replaced by `phrases[slot]`."""
    return _SLOT.sub(lambda match: phrases[match.group(1)], TEMPLATES[task][template])


def parse(sentence: str) -> Description | None:
    """The task, template and features a sentence states (synonyms understood; case, spaces and a
    final full stop ignored), or None when no template says it."""
    found = _match(sentence)
    if found is None:
        return None
    text, task, template, match = found
    features = {slot: _canonical(slot, match.group(slot)) for slot in TASK_FEATURES[task]}
    return Description(text, task, template, features)


def feature_words(sentence: str) -> dict[str, list[int]]:
    """Which words of a sentence (by position among its space-separated words) state each feature
    slot, or {} when no template says it."""
    found = _match(sentence)
    if found is None:
        return {}
    text, task, _, match = found
    starts = np.cumsum([0] + [len(w) + 1 for w in text.split()])[:-1]
    return {
        slot: [i for i, start in enumerate(starts) if match.start(slot) <= start < match.end(slot)]
        for slot in TASK_FEATURES[task]
    }


def _match(sentence: str) -> tuple[str, str, int, re.Match] | None:
    text = " ".join(sentence.lower().rstrip(" .").split())
    for task, template, pattern in _patterns():
        match = pattern.fullmatch(text)
        if match:
            return text, task, template, match
    return None


def feature_accuracy(pairs: list[tuple[Description, str]]) -> dict[str, float]:
    """The research's Table 5.1 metric: for (true description, generated sentence) pairs, the share
    of each feature column stated right, "object & colour" (every object and its colour right) and
    "all" (every feature of the sentence right). A sentence that does not parse gets every feature
    wrong; a column only counts descriptions whose task states it."""
    right: dict[str, list[bool]] = {c: [] for c in (*FEATURE_COLUMNS, "object & colour", "all")}
    for truth, sentence in pairs:
        said = parse(sentence)
        stated = said.features if said else {}
        for column, slots in FEATURE_COLUMNS.items():
            for slot in slots:
                if slot in truth.features:
                    right[column].append(stated.get(slot) == truth.features[slot])
        objects = [s for s in ("object", "colour", "target", "target_colour") if s in truth.features]
        right["object & colour"].append(all(stated.get(s) == truth.features[s] for s in objects))
        right["all"].append(stated == truth.features)
    return {column: float(np.mean(hits)) for column, hits in right.items() if hits}


@functools.cache
def _patterns() -> list[tuple[str, int, re.Pattern]]:
    patterns = []
    for task, templates in TEMPLATES.items():
        for index, template in enumerate(templates):
            parts = _SLOT.split(template)  # literal, slot, literal, slot, ...
            regex = "".join(
                re.escape(part) if i % 2 == 0 else f"(?P<{part}>{_alternatives(part)})"
                for i, part in enumerate(parts)
            )
            patterns.append((task, index, re.compile(regex)))
    return patterns


def _alternatives(slot: str) -> str:
    phrases = sorted((p for ps in synonyms(slot).values() for p in ps), key=len, reverse=True)
    return "|".join(map(re.escape, phrases))  # longest first: "left side of the table" before "left"


def _canonical(slot: str, phrase: str) -> str:
    return next(value for value, phrases in synonyms(slot).items() if phrase in phrases)


# the order of `annotation.features`: the six described features, then a pour's bowl and its colour
FEATURE_SLOTS = ("action", "agent", "direction", "object", "colour", "quantity", "target", "target_colour")
NOT_STATED = -1


def feature_codes(features: Mapping[str, str]) -> np.ndarray:
    """The features as indices into each slot's values (`FEATURE_SLOTS` order), -1 where the task's
    description does not state one: what a dataset frame carries as `annotation.features`."""
    return np.array(
        [list(synonyms(s)).index(features[s]) if s in features else NOT_STATED for s in FEATURE_SLOTS],
        dtype=np.int64,
    )


def feature_values(codes) -> dict[str, str]:
    """The inverse of `feature_codes`."""
    return {
        s: list(synonyms(s))[int(c)] for s, c in zip(FEATURE_SLOTS, codes, strict=True) if c != NOT_STATED
    }
