import numpy as np
import pytest
from mmhub.envs.tabletop.language import (
    AMOUNTS,
    TEST,
    TRAIN,
    InstructionError,
    amount_in,
    feature_label,
    pick_instruction,
    pour_instruction,
    readable_matches,
    unique_features,
)
from mmhub.envs.tabletop.objects import BY_NAME, CLASSES, NUM_CLASSES, get_class, sample_scene

RED_CUP, BLUE_CUP = BY_NAME["red_cup"], BY_NAME["blue_cup"]


def bowl(size, shape, colour):
    return BY_NAME[f"{size}_{shape}_{colour}_bowl"]


def test_the_23_classes_follow_the_research_numbering():
    assert len(CLASSES) == NUM_CLASSES == 23
    assert get_class(1).name == "small_round_yellow_bowl" and get_class(11).shape == "square"
    assert [get_class(i).name for i in (21, 22, 23)] == ["red_cup", "green_cup", "blue_cup"]
    with pytest.raises(ValueError, match="1..23"):
        get_class(24)


@pytest.mark.parametrize(
    "target, others, expected",
    [
        (bowl("small", "round", "red"), [], ()),  # the only bowl: no description
        (bowl("small", "round", "red"), [bowl("small", "round", "blue")], ("colour",)),
        (bowl("small", "round", "red"), [bowl("large", "round", "red")], ("size",)),
        (bowl("small", "round", "red"), [bowl("small", "square", "red")], ("shape",)),
        # red is shared with one, small with the other: two features; only size+shape tells it apart
        (
            bowl("small", "round", "red"),
            [bowl("large", "round", "red"), bowl("small", "square", "red")],
            ("size", "shape"),
        ),
        (
            bowl("small", "round", "red"),
            [bowl("large", "round", "red"), bowl("small", "square", "red"), bowl("small", "round", "blue")],
            ("colour", "size", "shape"),
        ),
    ],
)
def test_a_bowl_is_named_by_its_minimal_unique_features(target, others, expected):
    assert unique_features(target, others, np.random.default_rng(0)) == expected


def test_ties_between_minimal_sets_are_broken_at_random():
    target, other = bowl("small", "round", "red"), bowl("large", "square", "blue")
    chosen = {unique_features(target, [other], np.random.default_rng(s)) for s in range(40)}
    assert chosen == {("colour",), ("size",), ("shape",)}


def test_a_cup_gets_its_colour_only_when_there_are_two():
    bowls = [bowl("small", "round", "red"), bowl("large", "round", "green")]
    for seed in range(20):
        one = pick_instruction(RED_CUP, [RED_CUP, *bowls], np.random.default_rng(seed))
        two = pick_instruction(RED_CUP, [RED_CUP, BLUE_CUP, *bowls], np.random.default_rng(seed))
        assert one.features == () and not set(one.text.split()) & set(TRAIN["red"])
        assert two.features == ("colour",) and set(two.text.split()) & set(TRAIN["red"])


def test_sentences_speak_size_shape_colour_and_are_deterministic():
    # only size + shape tells the target apart here, so both are spoken, size first
    scene = [
        RED_CUP,
        bowl("small", "round", "red"),
        bowl("large", "round", "red"),
        bowl("small", "square", "red"),
    ]
    target = bowl("small", "round", "red")
    first = pour_instruction(target, "little", scene, np.random.default_rng(3))
    assert first == pour_instruction(target, "little", scene, np.random.default_rng(3))
    texts = {pour_instruction(target, "everything", scene, np.random.default_rng(s)).text for s in range(50)}
    assert len(texts) > 20  # templates x synonyms
    for text in texts:
        assert text == text.lower() and "  " not in text
        words = text.split()
        size = next(i for i, w in enumerate(words) if w in TRAIN["small"])
        shape = next(i for i, w in enumerate(words) if w in TRAIN["round"])
        assert size + 1 == shape and not set(words) & set(TRAIN["red"])


def test_a_feature_spoken_in_an_unknown_word_leaves_every_bowl_it_would_have_excluded():
    # the square bowl is told apart by its shape alone; in test words that is "quadrilateral"
    scene = [
        RED_CUP,
        bowl("small", "square", "red"),
        bowl("small", "round", "red"),
        bowl("small", "round", "green"),
    ]
    target = scene[1]
    instruction = pour_instruction(target, "little", scene, np.random.default_rng(0), words="test")
    assert instruction.features == ("shape",) and "quadrilateral" in instruction.text.split()
    assert readable_matches(instruction, target, scene, [], "test") == [target]
    # a reader without the word can only guess among the three bowls
    assert readable_matches(instruction, target, scene, ["quadrilateral"], "test") == scene[1:]
    # an unknown word elsewhere in the sentence takes nothing away
    assert readable_matches(instruction, target, scene, ["transfer"], "test") == [target]


def test_test_words_never_appear_in_training_sentences():
    test_phrases = {p for options in TEST.values() for p in options}
    assert not test_phrases & {p for options in TRAIN.values() for p in options}
    scene = [RED_CUP, BLUE_CUP, bowl("small", "round", "red"), bowl("large", "square", "pink")]
    train, test = [], []
    for seed in range(200):
        for words, out in (("train", train), ("test", test)):
            rng = np.random.default_rng(seed)
            out.append(pick_instruction(BLUE_CUP, scene, rng, words).text)
            out.append(
                pour_instruction(bowl("large", "square", "pink"), "everything", scene, rng, words).text
            )
    for phrase in test_phrases - {"little", "all"}:  # "a little", "all of it" are training amounts
        assert not any(f" {phrase} " in f" {t} " for t in train), phrase
    assert (
        any("beryl" in t for t in test)
        and any("collect" in t for t in test)
        and any("transfer" in t for t in test)
    )


def test_instructions_that_cannot_be_filled_are_refused():
    scene = [RED_CUP, bowl("small", "round", "red")]
    with pytest.raises(InstructionError, match="blue_cup"):
        pick_instruction(BLUE_CUP, scene, np.random.default_rng(0))
    with pytest.raises(InstructionError, match="not in the scene"):
        pour_instruction(bowl("large", "round", "red"), "little", scene, np.random.default_rng(0))
    with pytest.raises(InstructionError, match="unknown amount 'half'"):
        pour_instruction(bowl("small", "round", "red"), "half", scene, np.random.default_rng(0))
    with pytest.raises(InstructionError, match="unknown word set"):
        pick_instruction(RED_CUP, scene, np.random.default_rng(0), words="holdout")


def test_feature_labels_are_the_research_columns():
    assert feature_label(()) == "None"
    assert feature_label(("size", "colour")) == "C+S"
    assert feature_label(("colour", "size", "shape")) == "C+S+F"


def test_the_amount_is_read_back_from_every_pour_instruction():
    from mmhub.envs.tabletop.language import amount_in

    for seed in range(200):
        rng = np.random.default_rng(seed)
        plan = sample_scene(rng, np.array([0.0, -0.56]), np.zeros(2))
        kinds = [k for k, _, _ in plan.objects]
        for words in ("train", "test"):  # free-form sentences say amounts in words of their own
            for amount in AMOUNTS:
                text = pour_instruction(plan.bowl, amount, kinds, rng, words).text
                assert amount_in(text) == amount, text
    assert amount_in("pick up the small cup") is None


def test_free_form_sentences_name_the_scene_target_in_plain_words():
    from mmhub.envs.tabletop.language import free_form_sentences

    sentences = free_form_sentences()
    assert sum(map(len, sentences.values())) >= 50 and all(sentences.values())
    scene = [RED_CUP, BLUE_CUP, bowl("small", "round", "red"), bowl("large", "round", "red")]
    seen = set()
    for seed in range(60):
        pick = pick_instruction(BLUE_CUP, scene, np.random.default_rng(seed), "free_form")
        pour = pour_instruction(
            bowl("large", "round", "red"), "little", scene, np.random.default_rng(seed), "free_form"
        )
        assert (
            "{" not in pick.text + pour.text and pick.features == ("colour",) and pour.features == ("size",)
        )
        assert "blue" in pick.text.split() and "large" in pour.text.split(), (pick.text, pour.text)
        assert pick == pick_instruction(BLUE_CUP, scene, np.random.default_rng(seed), "free_form")
        seen |= {pick.text, pour.text}
    assert len(seen) > 40  # many phrasings, not one
    alone = pick_instruction(
        RED_CUP, [RED_CUP, bowl("small", "round", "red")], np.random.default_rng(0), "free_form"
    )
    assert alone.features == () and "red" not in alone.text.split()


def test_counterfactual_descriptions_differ_from_the_matching_one_in_their_aspect_only():
    from mmhub.envs.tabletop.counterfactuals import counterfactual_descriptions

    scene = ["red_cup", "small_round_yellow_bowl", "large_square_blue_bowl"]
    pick = {
        "subtask": "pick",
        "objects": scene,
        "target": "red_cup",
        "cup": "red_cup",
        "amount": None,
        "seed": 7,
    }
    pour = {**pick, "subtask": "pour", "target": "small_round_yellow_bowl", "amount": "little"}
    picks, pours = counterfactual_descriptions(pick), counterfactual_descriptions(pour)
    assert set(picks) == {"picking", "action"} and set(pours) == {"quantity", "shape", "action"}

    def changed(pair):
        return {w for w in pair[0].split() if w not in pair[1].split()}

    red, shapes = set(TRAIN["red"]), set(TRAIN["round"])
    assert len(changed(picks["picking"])) == 1 and changed(picks["picking"]) <= red  # the one cup's colour
    assert len(changed(pours["shape"])) == 1 and changed(pours["shape"]) <= shapes
    little = " ".join(TRAIN["little"]).split()
    assert changed(pours["quantity"]) and changed(pours["quantity"]) <= set(little)
    assert amount_in(pours["quantity"][0]) == "little" and amount_in(pours["quantity"][1]) == "everything"
    assert amount_in(picks["action"][1]) in AMOUNTS and amount_in(pours["action"][1]) is None
    assert counterfactual_descriptions(pour) == pours  # seeded by the episode


def test_scene_alternatives_name_another_object_of_the_scene_or_the_other_amount():
    from mmhub.envs.tabletop.counterfactuals import scene_alternatives

    scene = ["red_cup", "blue_cup", "small_round_yellow_bowl", "large_square_blue_bowl"]
    pick = {"subtask": "pick", "objects": scene, "target": "red_cup", "amount": None}
    (other_cup,) = scene_alternatives(pick, np.random.default_rng(0))
    assert any(w in other_cup.split() for w in TRAIN["blue"]) and not set(TRAIN["red"]) & set(
        other_cup.split()
    )
    pour = {**pick, "subtask": "pour", "target": "small_round_yellow_bowl", "amount": "little"}
    other_bowl, other_amount = scene_alternatives(pour, np.random.default_rng(0))
    blue_bowl = {*TRAIN["blue"], *TRAIN["large"], *TRAIN["square"]}  # whichever of them tells it apart
    assert amount_in(other_bowl) == "little" and blue_bowl & set(other_bowl.split())
    assert amount_in(other_amount) == "everything"
