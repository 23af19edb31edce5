"""The captioner: beam search returns the best sentences in order, Monte Carlo predict's shapes,
a model that learns to tell traces apart, the round trip, and the bad inputs refused by name."""

import itertools
import json

import numpy as np
import pytest
import torch
from mmhub.envs.describe.language import OBJECTS as DESCRIBE_OBJECTS
from mmhub.policies.captioner.configuration_captioner import JOINTS, CaptionerConfig
from mmhub.policies.captioner.modeling_captioner import CaptionerPolicy, beam_search, sayable
from mmhub.policies.captioner.processor_captioner import (
    TABLE_ALBEDO,
    CaptionSamples,
    Vocabulary,
    box_colours,
    build_vocabulary,
    hue_vector,
    paraphrase_words,
    recorded_regions,
    region_vectors,
)

from mmhub.errors import CheckpointError, ConfigError
from mmhub.policy import load_policy

SENTENCES = ["the left robot picked up the red cup", "the right robot opened the saucepan"]


def small_captioner(**overrides) -> CaptionerPolicy:
    torch.manual_seed(0)
    config = CaptionerConfig(
        inputs="joints",
        vocabulary=build_vocabulary(SENTENCES),
        hidden_size=16,
        embedding_size=8,
        attention_size=8,
        trace_stride=1,
        max_words=10,
        **overrides,
    )
    return CaptionerPolicy(config)


class PositionModel(torch.nn.Module):
    """Next-word logits that depend on the position only, and sentences of one length (<eos> only
    after the last word): the best sentences are then the best words per position, which a beam
    of width k must find exactly; enumeration checks it."""

    def __init__(self, vocabulary: Vocabulary, positions: int) -> None:
        super().__init__()
        self.table = torch.randn(positions, len(vocabulary), generator=torch.Generator().manual_seed(3)) * 2
        self.table[:-1, vocabulary.end] = float("-inf")

    def start(self, memory):
        return {"position": torch.zeros(memory["x"].shape[0], dtype=torch.long)}

    def step(self, memory, state, words):
        return self.table[state["position"]], {"position": state["position"] + 1}


def test_beam_search_returns_the_five_best_sentences_in_order():
    vocabulary = Vocabulary(build_vocabulary(["a b c d"]))  # 4 specials and 4 words
    max_words = 3
    model = PositionModel(vocabulary, max_words + 1)
    log_probs = torch.log_softmax(sayable(model.table, vocabulary), -1)  # over the words said
    content = [vocabulary.index[w] for w in "abcd"]
    brute = []
    for words in itertools.product(content, repeat=max_words):
        ids = [*words, vocabulary.end]
        brute.append((ids, float(sum(log_probs[p, i] for p, i in enumerate(ids)))))
    brute.sort(key=lambda pair: -pair[1])
    found = beam_search(model, {"x": torch.zeros(2, 1)}, vocabulary, 5, max_words)
    for beams in found:  # both batch items are the same problem
        assert [ids for ids, _ in beams] == [ids for ids, _ in brute[:5]]
        np.testing.assert_allclose([s for _, s in beams], [s for _, s in brute[:5]], rtol=1e-5)


def test_beam_search_keeps_a_finished_sentence_at_its_own_score():
    """A short sentence that beats every long one is returned first, whatever came after it."""
    vocabulary = Vocabulary(build_vocabulary(["a b"]))
    table = torch.full((4, len(vocabulary)), -5.0)
    table[0, vocabulary.index["a"]] = 5.0
    table[1, vocabulary.end] = 5.0  # "a <eos>" is nearly certain
    model = PositionModel(vocabulary, 4)
    model.table = table
    beams = beam_search(model, {"x": torch.zeros(1, 1)}, vocabulary, 3, 3)[0]
    assert beams[0][0] == [vocabulary.index["a"], vocabulary.end]
    scores = [s for _, s in beams]
    assert scores == sorted(scores, reverse=True)


def test_monte_carlo_predict_gives_a_distribution_and_spread_per_word():
    policy = small_captioner()
    trace = np.random.default_rng(0).normal(size=(30, 14)).astype(np.float32)
    found = policy.predict({JOINTS: trace}, samples=64)
    positions, words = found.mean.shape
    assert words == len(policy.vocabulary) and found.std.shape == (positions, words)
    assert 1 <= positions <= policy.config.max_words + 1
    torch.testing.assert_close(found.mean.sum(-1), torch.ones(positions))
    assert (found.std >= 0).all() and found.std.sum() > 0, "dropout copies must differ"
    assert found.extras["words"][-1] == "<eos>" and found.extras["word_std"].shape == (positions,)
    greedy = policy.predict({JOINTS: trace}, samples=1)
    assert (greedy.std == 0).all()
    assert greedy.extras["sentence"] == policy.describe({JOINTS: trace}, beam=False)


def test_the_captioner_learns_which_trace_says_which_sentence(one_torch_thread):
    """Two kinds of trace, two sentences: after training, beam search says each one's."""
    policy = small_captioner(attention_dropout=0.1)
    rng = np.random.default_rng(1)
    traces = torch.from_numpy(rng.normal(size=(16, 20, 14)).astype(np.float32))
    traces[8:, :, 0] += 3.0  # the second kind moves its first joint
    words = [torch.tensor(policy.vocabulary.encode(SENTENCES[i // 8], 10)) for i in range(16)]
    padded = torch.nn.utils.rnn.pad_sequence(words, batch_first=True, padding_value=policy.vocabulary.pad)
    batch = {
        "trace": traces,
        "trace_length": torch.full((16,), 20),
        "words": padded,
        "word_length": torch.tensor([len(w) for w in words]),
    }
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    for _ in range(150):
        policy.train()
        loss = policy(batch)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    said = policy.describe_batch({k: batch[k] for k in ("trace", "trace_length")})
    assert said[:8] == [SENTENCES[0]] * 8 and said[8:] == [SENTENCES[1]] * 8


def test_round_trip_keeps_the_sentences(tmp_path):
    policy = small_captioner(architecture="transformer")
    trace = np.random.default_rng(2).normal(size=(25, 14)).astype(np.float32)
    policy.save_pretrained(tmp_path)
    loaded = load_policy(tmp_path)
    assert loaded.describe({JOINTS: trace}) == policy.describe({JOINTS: trace})
    assert loaded.vocabulary.words == policy.vocabulary.words


def test_a_checkpoint_whose_vocabulary_does_not_match_is_refused(tmp_path):
    small_captioner().save_pretrained(tmp_path)
    config = json.loads((tmp_path / "config.json").read_text())
    config["vocabulary"] = [*config["vocabulary"][:-1], "teapot"]  # same size, other words
    (tmp_path / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match="vocabulary"):
        load_policy(tmp_path)


def test_bad_inputs_are_refused_by_name(tmp_path):
    policy = small_captioner()
    with pytest.raises(ValueError, match=r"\(frames, 14\).*\(30, 7\)"):
        policy.predict({JOINTS: np.zeros((30, 7), np.float32)})
    with pytest.raises(KeyError, match=JOINTS):
        policy.predict({})
    with pytest.raises(CheckpointError, match="holds no policy"):
        CaptionerPolicy(CaptionerConfig(detector_run=str(tmp_path)))
    with pytest.raises(CheckpointError, match="vocabulary must start with"):
        CaptionerPolicy(CaptionerConfig(inputs="joints", vocabulary=["the", "cup"]))
    with pytest.raises(ConfigError, match="inputs"):
        CaptionerConfig(inputs="sound")
    images = CaptionerPolicy(CaptionerConfig(feature_shapes={"observation.images.overview": [3, 8, 8]}))
    with pytest.raises(KeyError, match="annotation.objects"):
        images.predict({JOINTS: np.zeros((5, 14)), "observation.images.overview": np.zeros((2, 8, 8, 3))})


def test_recorded_regions_run_left_to_right_not_in_the_suites_slot_order():
    """Slot 0 holds the acted object: in that order the regions would give it away."""
    labels = torch.zeros(1, 15)
    labels[0, :5] = torch.tensor([3, 0.1, 0.7, 0.3, 0.9])  # acted object, right
    labels[0, 5:10] = torch.tensor([5, 0.1, 0.1, 0.3, 0.3])  # a distractor, left
    regions = recorded_regions(torch.zeros(1, 3, 8, 8), labels, num_classes=10)
    classes = regions[0, :, 5:15].argmax(-1)
    assert classes.tolist()[:2] == [4, 2] and regions[0, 2].abs().sum() == 0  # empty slot last


def test_paired_regions_put_each_objects_first_and_last_region_side_by_side():
    """One element per object, left to right as the scene started, its last box beside its first:
    the acted object (slot 0) is the one whose halves differ, wherever it went."""
    first, last = torch.zeros(15), torch.zeros(15)
    first[:5] = torch.tensor([3, 0.1, 0.7, 0.3, 0.9])  # acted object, right at the start
    last[:5] = torch.tensor([3, 0.0, 0.0, 0.2, 0.2])  # ... carried to the far left
    first[5:10] = last[5:10] = torch.tensor([5, 0.1, 0.3, 0.3, 0.5])  # a distractor, unmoved
    regions = recorded_regions(torch.zeros(2, 3, 8, 8), torch.stack([first, last]), 10, paired=True)
    width = regions.shape[-1] // 2
    assert regions.shape == (1, 3, 2 * width)
    distractor, acted = regions[0, 0], regions[0, 1]
    assert acted[5:15].argmax() == 2 and distractor[5:15].argmax() == 4
    torch.testing.assert_close(acted[width : width + 4], last[1:5])
    assert torch.equal(distractor[:width], distractor[width:]) and regions[0, 2].abs().sum() == 0


def test_class_words_name_the_class_the_region_attention_rests_on():
    """The class -> word map is one for every task: raising the glass class's weight on "glass"
    raises that word's logit where the attended region is a glass, and nowhere else."""
    torch.manual_seed(0)
    shapes = {"observation.images.overview": [3, 8, 8]}
    policy = CaptionerPolicy(CaptionerConfig(feature_shapes=shapes, inputs="images", class_words=True))
    assert not hasattr(CaptionerPolicy(CaptionerConfig(feature_shapes=shapes)).model, "class_words")
    glass, word = DESCRIBE_OBJECTS.index("glass"), policy.vocabulary.index["glass"]
    model = policy.model.eval()

    def first_logits(kind: str) -> torch.Tensor:
        labels = torch.tensor([[DESCRIBE_OBJECTS.index(kind) + 1, 0.1, 0.1, 0.3, 0.3]] * 2)  # one slot
        memory = model.encode({"regions": policy.image_regions(torch.zeros(2, 3, 8, 8), labels)})
        return model.step(memory, model.start(memory), torch.tensor([policy.vocabulary.start]))[0]

    logits = {}
    with torch.no_grad():
        for kind in ("glass", "can"):
            before = first_logits(kind)
            model.class_words.weight[word, glass] += 5.0
            logits[kind] = first_logits(kind) - before
            model.class_words.weight[word, glass] -= 5.0
    assert logits["glass"][0, word] == pytest.approx(5.0, abs=1e-4)  # one region: all the attention
    assert logits["glass"].abs().sum() == pytest.approx(5.0, abs=1e-3)  # ... and only that word
    assert logits["can"].abs().max() < 1e-5


def test_paraphrases_say_the_same_features_in_other_words():
    """A training batch draws each episode's sentence from its description and paraphrases of it:
    other templates and synonyms, never other features."""
    from mmhub.envs.describe.language import describe, parse

    rng = np.random.default_rng(0)
    truth = [
        describe("pick", {"agent": "left", "direction": "left", "object": "cup", "colour": "red"}, rng).text,
        describe("open", {"agent": "right", "direction": "middle", "object": "saucepan"}, rng).text,
    ]
    policy = CaptionerPolicy(CaptionerConfig(inputs="joints", paraphrases=6))
    words, lengths = paraphrase_words(policy, truth)
    assert words.shape[:2] == lengths.shape == (2, 7)
    samples = CaptionSamples(None, [0, 1], {"paraphrases": words, "paraphrase_lengths": lengths}, truth)
    said = {0: set(), 1: set()}
    for _ in range(20):
        batch = samples.get_batch(torch.tensor([0, 1]))
        for row in (0, 1):
            ids = batch["words"][row, : int(batch["word_length"][row])]
            said[row].add(policy.vocabulary.decode(ids[1:]))
    for row in (0, 1):
        assert policy.vocabulary.decode(words[row, 0, 1:]) == truth[row]  # the recorded one first
        assert len(said[row]) > 1
        assert all(parse(s).features == parse(truth[row]).features for s in said[row])


def test_hue_is_a_unit_vector_at_the_colours_angle():
    colours = torch.tensor(
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.9, 0.6, 0.6], [0.5, 0.5, 0.5]]
    )
    hue = hue_vector(colours)
    degrees = torch.rad2deg(torch.atan2(hue[:4, 1], hue[:4, 0]))
    torch.testing.assert_close(degrees, torch.tensor([0.0, 120.0, -120.0, 0.0]), atol=1e-3, rtol=0)
    torch.testing.assert_close(hue[:4].norm(dim=-1), torch.ones(4))  # pale red: as large as red
    assert hue[4].abs().sum() == 0  # a grey has no hue


def test_box_colours_average_inside_each_box():
    images = torch.zeros(1, 3, 8, 8)
    images[0, 0, :4, :4] = 1.0  # a red top-left quarter
    boxes = torch.tensor([[[0.0, 0.0, 0.5, 0.5], [0.5, 0.5, 1.0, 1.0]]])
    colours = box_colours(images, boxes)
    torch.testing.assert_close(colours[0, 0], torch.tensor([1.0, 0.0, 0.0]))
    torch.testing.assert_close(colours[0, 1], torch.zeros(3))


def test_white_balance_undoes_a_coloured_light():
    from mmhub.envs.common.world import TABLE_COLOUR

    assert TABLE_ALBEDO == pytest.approx(TABLE_COLOUR[:3])
    albedo = torch.tensor([0.8, 0.2, 0.3])  # a red object on the table
    boxes = torch.tensor([[[0.25, 0.25, 0.5, 0.5], [0.0, 0.0, 0.0, 0.0]]])
    classes = torch.tensor([[3, 0]])  # the second slot is empty: its zero box covers nothing
    seen = {}
    for light in ([1.0, 1.0, 1.0], [0.5, 0.8, 1.2]):  # white, then a blue light
        light = torch.tensor(light)
        image = (torch.tensor(TABLE_ALBEDO)[:, None, None] * light[:, None, None]).expand(3, 8, 8).clone()
        image[:, 2:4, 2:4] = (albedo * light)[:, None, None]
        image = image.clamp(0, 1)[None]
        raw = region_vectors(image, boxes, torch.ones(1, 2), classes, 10, hue=True)
        white = region_vectors(image, boxes, torch.ones(1, 2), classes, 10, hue=True, white_balance=True)
        seen[tuple(light.tolist())] = raw[0, 0, -5:], white[0, 0, -5:]
    (raw_white, balanced_white), (raw_blue, balanced_blue) = seen.values()
    torch.testing.assert_close(balanced_white[:3], albedo)  # under a white light: the albedo itself
    torch.testing.assert_close(balanced_blue, balanced_white)  # the blue light undone, hue included
    assert (raw_blue[3:] - raw_white[3:]).norm() > 0.3  # without: the hue turned by the light


def test_a_config_from_before_white_balance_keeps_the_raw_colours():
    payload = CaptionerConfig().to_dict()
    assert payload.pop("white_balance") is True  # the default now
    assert CaptionerConfig.from_dict(payload).white_balance is False  # what it was trained on
    assert CaptionerConfig.from_dict({**payload, "white_balance": True}).white_balance is True


# --- end to end: the common training loop on a recorded describe dataset -------------------------
def describe_dataset(root, frame_factory, episodes: int = 6):
    """Synthetic describe episodes (random frames, real descriptions of every task)."""
    from mmhub.envs.describe.language import TASKS, describe
    from mmhub.envs.describe.suite import SCHEMA

    from mmhub.datasets.recorder import DatasetRecorder
    from mmhub.suite import Episode

    rng = np.random.default_rng(0)
    features = {
        "pick": {"action": "pick", "agent": "left", "direction": "left", "object": "cup", "colour": "red"},
        "pour": {
            "action": "pour", "agent": "right", "direction": "middle", "object": "mug", "colour": "blue",
            "target": "round bowl", "target_colour": "green", "quantity": "little",
        },
        "exchange": {"action": "exchange", "agent": "left", "object": "can", "colour": "pink"},
        "open": {"action": "open", "agent": "right", "direction": "right", "object": "saucepan"},
        "twist": {"action": "twist", "agent": "left", "object": "jar", "colour": "yellow"},
    }  # fmt: skip
    recorder = DatasetRecorder(root, SCHEMA)
    for seed in range(episodes):
        task = TASKS[seed % len(TASKS)]
        text = describe(task, features[task], rng).text
        frames = []
        for _ in range(int(rng.integers(8, 14))):
            frame = frame_factory(SCHEMA, rng, text)
            frame["annotation.objects"] = np.tile(np.float32([1, 0.2, 0.2, 0.4, 0.4]), 5)
            frames.append(frame)
        recorder.append(Episode(frames, {"seed": seed, "task": task, "teaching_modality": "scripted"}))
    return root


def untrained_detector(root, image_hw):
    """A describe detector run with random weights: its regions are noise, but real ones in shape."""
    from mmhub.policies.detector.configuration_detector import IMAGE, LABELS, DetectorConfig
    from mmhub.policies.detector.modeling_detector import DetectorPolicy

    torch.manual_seed(0)
    shapes = {IMAGE: [3, *image_hw], LABELS: [25]}
    config = DetectorConfig(feature_shapes=shapes, classes="describe", num_classes=10, slots=5,
                            channels=[4, 4, 4], feature_dim=4, head_dim=4)  # fmt: skip
    DetectorPolicy(config).save_pretrained(root)
    (root / "run.json").write_text(json.dumps({"family": "detector", "suite": "describe"}))
    return root


@pytest.mark.slow
@pytest.mark.parametrize("regions", ["recorded", "detector"])
def test_mmhub_train_and_eval_write_the_feature_table_and_coco_metrics(tmp_path, frame_factory, regions):
    from mmhub.envs.describe.suite import IMAGE_SIZE

    from mmhub.evaluation import evaluate
    from mmhub.training import train

    data = describe_dataset(tmp_path / "ds", frame_factory)
    overrides = {"steps": "4", "eval_every": "2", "hidden_size": "16", "attention_size": "8", "regions": "3"}
    if regions == "detector":
        overrides["detector_run"] = str(untrained_detector(tmp_path / "detector", IMAGE_SIZE))
    run = train("captioner", data, tmp_path / "run", overrides=overrides, progress=False)
    evaluate(run, tmp_path / "eval", dataset=data, progress=False)
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())["offline"]
    assert {"features/all", "features/action", "coco/METEOR", "coco/CIDEr", "loss"} <= set(metrics)
    assert all(0 <= metrics[k] <= 1 for k in ("features/all", "coco/BLEU-4", "coco/METEOR"))
    report = (tmp_path / "eval" / "report.md").read_text()
    assert "Described features read back by the parser" in report and "METEOR" in report
    policy = load_policy(run)
    assert policy.vocabulary.words[:4] == ["<pad>", "<soc>", "<eos>", "<unk>"]


def test_a_dataset_of_another_suite_is_refused_and_leaves_no_run(tmp_path, frame_factory):
    from mmhub.envs.tabletop.suite import SCHEMA

    from mmhub.datasets.recorder import DatasetRecorder
    from mmhub.errors import DatasetError
    from mmhub.suite import Episode
    from mmhub.training import train

    rng = np.random.default_rng(0)
    recorder = DatasetRecorder(tmp_path / "tabletop", SCHEMA)
    for seed in range(3):
        frames = [frame_factory(SCHEMA, rng, "pick up the red cup") for _ in range(4)]
        recorder.append(Episode(frames, {"seed": seed, "teaching_modality": "scripted"}))
    with pytest.raises(DatasetError, match="'tabletop' dataset"):
        train("captioner", tmp_path / "tabletop", tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
