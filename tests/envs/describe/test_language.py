"""The describe suite's descriptions: the parser inverts the generator for every template and synonym."""

import numpy as np
import pytest
from mmhub.envs.describe.language import (
    HELD_OUT,
    OBJECTS,
    TASK_FEATURES,
    TASKS,
    TEMPLATES,
    Description,
    DescriptionError,
    describe,
    feature_accuracy,
    feature_words,
    parse,
    render,
    synonyms,
    vocabulary,
)

EXAMPLE = {  # one value per feature; every task takes the ones it states
    "agent": "left",
    "direction": "middle",
    "object": "mug",
    "colour": "red",
    "target": "round bowl",
    "target_colour": "orange",
    "quantity": "little",
}


def first_phrases(task: str, features: dict[str, str]) -> dict[str, str]:
    features = {**features, "action": task}
    return {slot: synonyms(slot)[features[slot]][0] for slot in TASK_FEATURES[task]}


def test_every_template_states_exactly_its_tasks_features():
    import re

    for task, templates in TEMPLATES.items():
        assert len(templates) == 5, "five templates per task, as the research"
        for template in templates:
            slots = re.findall(r"<(\w+)>", template)
            assert sorted(slots) == sorted(TASK_FEATURES[task]), template


def test_no_phrase_says_two_values_of_one_slot():
    for slot in {s for features in TASK_FEATURES.values() for s in features}:
        phrases = [p for ps in synonyms(slot).values() for p in ps]
        assert len(phrases) == len(set(phrases)), slot


def test_the_parser_inverts_the_generator_for_every_template_and_synonym():
    checked = 0
    for task in TASKS:
        truth = {**{f: EXAMPLE[f] for f in TASK_FEATURES[task] if f != "action"}, "action": task}
        for template in range(len(TEMPLATES[task])):
            for slot in TASK_FEATURES[task]:
                for value, phrases in synonyms(slot).items():
                    if slot == "action" and value != task:
                        continue  # a task's sentences say its own action
                    for phrase in phrases:
                        features = {**truth, slot: value}
                        sentence = render(task, template, {**first_phrases(task, features), slot: phrase})
                        parsed = parse(sentence)
                        assert parsed is not None, sentence
                        assert (parsed.task, parsed.template, parsed.features) == (task, template, features)
                        checked += 1
    assert checked > 1000


def test_random_descriptions_parse_back_and_read_as_sentences():
    rng = np.random.default_rng(0)
    for _ in range(300):
        task = TASKS[int(rng.integers(len(TASKS)))]
        made = describe(task, {f: EXAMPLE[f] for f in TASK_FEATURES[task] if f != "action"}, rng)
        assert parse(made.text.capitalize() + ".") == made, "case and a full stop do not matter"
        assert "  " not in made.text and "<" not in made.text


def test_the_example_sentence_of_the_issue_parses():
    said = parse(
        "The left robot poured the red mug partially into the orange round bowl on the middle of the table"
    )
    assert said is not None and said.task == "pour"
    assert said.features == {
        **{f: EXAMPLE[f] for f in TASK_FEATURES["pour"] if f != "action"},
        "action": "pour",
    }
    assert parse("the robot did something") is None


def test_feature_words_point_at_the_words_that_state_each_feature():
    sentence = (
        "the left robot poured the red mug partially into the orange round bowl on the middle of the table"
    )
    words = sentence.split()
    spans = feature_words(sentence)
    said = {slot: " ".join(words[i] for i in positions) for slot, positions in spans.items()}
    assert said == {
        "agent": "left robot", "action": "poured", "colour": "red", "object": "mug", "quantity": "partially",
        "target_colour": "orange", "target": "round bowl", "direction": "middle of the table",
    }  # fmt: skip
    assert feature_words("the robot did something") == {}


def test_the_vocabulary_holds_every_word_a_description_says():
    words = set(vocabulary())
    rng = np.random.default_rng(4)
    for task in TASKS:
        for _ in range(20):
            features = {**EXAMPLE, "object": rng.choice(OBJECTS)}
            text = describe(task, {s: features.get(s, task) for s in TASK_FEATURES[task]}, rng).text
            assert set(text.split()) <= words, text


def test_feature_accuracy_counts_each_column_and_all():
    rng = np.random.default_rng(1)
    pick = describe("pick", {f: EXAMPLE[f] for f in TASK_FEATURES["pick"] if f != "action"}, rng)
    pour = describe("pour", {f: EXAMPLE[f] for f in TASK_FEATURES["pour"] if f != "action"}, rng)
    wrong_colour = render("pick", 0, {**first_phrases("pick", {**pick.features, "colour": "blue"})})
    scores = feature_accuracy([(pick, pick.text), (pick, wrong_colour), (pour, "nothing happened")])
    assert scores["action"] == pytest.approx(2 / 3) and scores["agent"] == pytest.approx(2 / 3)
    # colours: pick right, pick wrong, the unparsed pour's two (cup and bowl) wrong
    assert scores["colour"] == pytest.approx(1 / 4) and scores["object"] == pytest.approx(2 / 4)
    assert scores["quantity"] == 0.0, "only the pour states a quantity"
    assert scores["all"] == pytest.approx(1 / 3) and scores["object & colour"] == pytest.approx(1 / 3)


def test_held_out_pairs_name_real_objects_of_their_tasks():
    assert set(HELD_OUT) <= set(TASKS) and set(HELD_OUT.values()) <= set(OBJECTS)


@pytest.mark.parametrize(
    "task, features, message",
    [
        ("juggle", {}, "unknown task 'juggle'"),
        ("pick", {"agent": "left", "object": "cup", "colour": "red"}, r"needs \['direction'\]"),
        ("pick", {**EXAMPLE, "colour": "purple"}, "colour 'purple' is not one of"),
        ("open", {**EXAMPLE, "object": "teapot"}, "object 'teapot' is not one of"),
    ],
)
def test_bad_features_are_refused_by_name(task, features, message):
    with pytest.raises(DescriptionError, match=message):
        describe(task, features, np.random.default_rng(0))


def test_a_description_is_plain_data():
    made = describe("twist", {"agent": "right", "object": "jar", "colour": "green"}, np.random.default_rng(2))
    assert isinstance(made, Description) and made.features["action"] == "twist"
