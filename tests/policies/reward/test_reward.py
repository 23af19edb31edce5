import json
import math

import numpy as np
import pytest
import torch
from mmhub.policies.reward.configuration_reward import RewardConfig
from mmhub.policies.reward.modeling_reward import RewardPolicy, frame_planes, relations
from mmhub.policies.reward.processor_reward import (
    Episode,
    PairSamples,
    SentenceFeatures,
    pad_sequences,
    token_ids,
)
from mmhub.policies.reward.sarsa import SarsaLambda, TileCoder

from mmhub.errors import ConfigError, DatasetError
from mmhub.policy import load_policy

SHAPES = {"observation.state": [2], "action": [3], "annotation.behaviour": [1]}
STATS = {
    "observation.state": {"min": np.array([-1.2, -0.07]), "max": np.array([0.6, 0.07])},
    "action": {"min": np.zeros(3), "max": np.ones(3)},
}


@pytest.fixture(autouse=True)
def one_thread(one_torch_thread):
    """Every test here on one torch thread (`one_torch_thread`)."""


def small_policy(**overrides) -> RewardPolicy:
    torch.manual_seed(0)
    options = {"language_encoder": "learned", "max_length": 40, "model_size": 16, "mlp_hidden": 16}
    config = RewardConfig(feature_shapes=SHAPES, **{**options, **overrides})
    return RewardPolicy(config, stats=STATS).eval()


def trajectory(rng: np.random.Generator, steps: int = 24) -> dict[str, np.ndarray]:
    state = np.stack([rng.uniform(-1.2, 0.6, steps), rng.uniform(-0.07, 0.07, steps)], 1)
    return {"observation.state": state, "action": np.eye(3)[rng.integers(0, 3, steps)]}


def test_tokenizer_is_the_wheels_wordpiece_and_refuses_an_empty_sentence():
    ids = token_ids("The car reaches the TOP!", max_tokens=32)
    assert ids[0] == 101 and ids[-1] == 102  # [CLS] ... [SEP] of the BERT vocabulary
    assert len(token_ids(" ".join(["top"] * 50), max_tokens=10)) == 10
    assert token_ids(" ".join(["top"] * 50), max_tokens=10)[-1] == 102
    for empty in ("", "   ", "\t"):
        with pytest.raises(ValueError, match="empty sentence"):
            token_ids(empty, max_tokens=32)


def test_minilm_features_are_the_frozen_encoders_and_cached():
    features = SentenceFeatures(RewardConfig(feature_shapes=SHAPES))
    top, summit = features("the car reaches the top"), features("the car reaches the summit")
    assert top.shape == (7, 384) and not top.requires_grad
    assert features("the car reaches the top") is top  # cached per sentence
    stays = features("the car stays in the valley")
    cosine = lambda a, b: float(torch.nn.functional.cosine_similarity(a.mean(0), b.mean(0), dim=0))  # noqa: E731
    assert cosine(top, summit) > cosine(top, stays)  # synonyms lie closer than another behaviour


def test_routing_mask_blocks_what_is_not_routed():
    rng = np.random.default_rng(0)
    text = "the car reaches the top"
    base = trajectory(rng)
    changed = {**base, "action": np.eye(3)[rng.integers(0, 3, 24)]}
    # the sentence reads the motion only; nobody reads the actions but their own channel
    policy = small_policy(routing=[[0, 1, 0], [1, 0, 0], [1, 0, 0]])

    def tokens(t):
        channels = policy.processor(t)
        inputs = {"language": policy._language([text])}
        from mmhub.policies.reward.processor_reward import pad_sequences

        inputs.update({n: pad_sequences([channels[n]]) for n in ("motion", "action")})
        return policy.model.channel_tokens(inputs)

    with torch.no_grad():
        before, after = tokens(base), tokens(changed)
    assert torch.equal(before["language"], after["language"])
    assert torch.equal(before["motion"], after["motion"])
    assert not torch.allclose(before["action"], after["action"])
    routed = small_policy()  # default: the sentence reads the actions too
    with torch.no_grad():
        assert routed.score([base], [text])[0] != routed.score([changed], [text])[0]
        policy_out = [policy.score([t], [text])[0] for t in (base, changed)]
    assert policy_out[0] != policy_out[1]  # the action channel's own token still reaches the head


def test_contrastive_loss_rewards_the_matching_pair(monkeypatch):
    policy = small_policy(loss="contrastive")  # eq. 6.3 alone
    rng = np.random.default_rng(1)
    channels = [policy.processor(trajectory(rng)) for _ in range(2)]
    batch = {"a": channels[:1], "b": channels[1:], "text_a": ["the car reaches the top"], "text_b": ["stays"]}
    # score order in forward: (a, va), (b, va), (b, vb), (a, vb)
    monkeypatch.setattr(policy, "score_channels", lambda c, t: torch.tensor([3.0, -3.0, 2.0, -2.0]))
    right = float(policy(batch)["loss"])
    monkeypatch.setattr(policy, "score_channels", lambda c, t: torch.tensor([-3.0, 3.0, -2.0, 2.0]))
    wrong = float(policy(batch)["loss"])
    assert right < math.log(2) < wrong
    expected = 0.5 * (math.log1p(math.exp(-6)) + math.log1p(math.exp(-4)))
    assert right == pytest.approx(expected, rel=1e-5)


def test_symmetric_loss_also_ranks_each_trajectorys_own_sentence_first(monkeypatch):
    policy = small_policy(loss="symmetric")
    rng = np.random.default_rng(1)
    channels = [policy.processor(trajectory(rng)) for _ in range(2)]
    batch = {"a": channels[:1], "b": channels[1:], "text_a": ["the car reaches the top"], "text_b": ["stays"]}
    # (a, va), (b, va), (b, vb), (a, vb): each sentence ranks its own trajectory first, but a scores
    # higher with b's sentence than with its own; eq. 6.3 cannot see that, the symmetric loss can
    scores = torch.tensor([3.0, -3.0, 6.0, 4.0])
    monkeypatch.setattr(policy, "score_channels", lambda c, t: scores)
    trajectories = 0.5 * (math.log1p(math.exp(-6)) + math.log1p(math.exp(-2)))
    sentences = 0.5 * (math.log1p(math.exp(1)) + math.log1p(math.exp(-9)))  # a: 3 - 4, b: 6 - (-3)
    assert float(policy(batch)["loss"]) == pytest.approx(0.5 * trajectories + 0.5 * sentences, rel=1e-5)
    policy.config.loss = "contrastive"
    assert float(policy(batch)["loss"]) == pytest.approx(trajectories, rel=1e-5)


def test_a_scene_alternative_ranks_below_the_trajectorys_own_sentence(monkeypatch):
    policy = small_policy(loss="symmetric")
    rng = np.random.default_rng(1)
    channels = [policy.processor(trajectory(rng)) for _ in range(2)]
    batch = {"a": channels[:1], "b": channels[1:], "text_a": ["the car reaches the top"], "text_b": ["stays"]}
    # (a, va), (b, va), (b, vb), (a, vb), then (a, its alternative) when there is one
    scores = torch.tensor([3.0, -3.0, 2.0, -2.0, 5.0])
    monkeypatch.setattr(policy, "score_channels", lambda c, t: scores[: len(c)])
    without = float(policy(batch)["loss"])
    assert float(policy({**batch, "text_alternative": [None]})["loss"]) == without
    # a's own sentence scores 3, the alternative its scene could have had 5: a quarter of its loss
    with_alternative = float(policy({**batch, "text_alternative": ["swings in the middle"]})["loss"])
    assert with_alternative == pytest.approx(without + 0.25 * math.log1p(math.exp(2)), rel=1e-5)


def _episodes(rng, per_class: int = 3) -> list[Episode]:
    policy = small_policy()
    episodes = []
    for behaviour, text in enumerate(["stays at the bottom", "swings in the middle", "reaches the top"]):
        for _ in range(per_class):
            so_far = torch.tensor(sorted(rng.integers(0, behaviour + 1, 30)))
            so_far[-1] = behaviour
            episodes.append(
                Episode(policy.processor(trajectory(rng, 30)), behaviour, so_far, f"the car {text}", 30, {})
            )
    return episodes


def test_pairs_are_of_different_behaviours_and_prefixes_carry_their_class():
    rng = np.random.default_rng(2)
    episodes = _episodes(rng)
    samples = PairSamples(episodes, small_policy(prefix_fraction=1.0, min_prefix=5).config, random=False)
    for row in range(len(samples)):
        pair = samples.pair(row, torch.Generator().manual_seed(row))
        assert pair["class_a"] != pair["class_b"]
        length = len(pair["a"]["motion"])
        assert 5 <= length <= 30
        assert pair["class_a"] == int(episodes[row].so_far[length - 1])
        described = {e.sentence for e in episodes if e.behaviour == pair["class_a"]}
        assert pair["text_a"] in described
    first, again = samples.get_batch(torch.arange(4)), samples.get_batch(torch.arange(4))
    assert first["text_b"] == again["text_b"] and torch.equal(first["class_b"], again["class_b"])
    with pytest.raises(DatasetError, match="at least two behaviours"):
        PairSamples([e for e in episodes if e.behaviour == 0], samples.config, random=True)


def test_prefix_scores_are_every_strideth_prefix_with_its_class_so_far():
    rng = np.random.default_rng(4)
    policy = small_policy()
    samples = PairSamples(_episodes(rng, per_class=1), policy.config, random=False)
    rewards, so_far = policy.prefix_scores(samples, "the car reaches the top")
    lengths = [*range(1, 31, policy.config.stride), 30]  # each 30-frame episode, its end included
    assert len(rewards) == len(so_far) == 3 * len(lengths)
    expected = torch.cat([e.so_far[torch.tensor(lengths) - 1] for e in samples.episodes])
    assert (so_far == expected.numpy()).all()
    cut = samples.episodes[2].cut(lengths[1], policy.config.image_every)  # a prefix scores as itself
    assert rewards[len(lengths) * 2 + 1] == pytest.approx(
        float(policy.score_channels([cut], ["the car reaches the top"]).detach()[0]), abs=1e-5
    )


def test_near_pairs_differ_in_one_behaviour_field():
    records = [
        {"subtask": "pick", "target": "red_cup", "amount": None},
        {"subtask": "pick", "target": "blue_cup", "amount": None},
        {"subtask": "pour", "target": "small_round_red_bowl", "amount": "little"},
        {"subtask": "pour", "target": "small_round_red_bowl", "amount": "everything"},
    ]
    rng = np.random.default_rng(6)
    policy = small_policy(behaviour_key="episode:subtask,target,amount", prefix_key="", near_fraction=1.0)
    episodes = [
        Episode(policy.processor(trajectory(rng)), c, None, "x", 24, r) for c, r in enumerate(records)
    ]
    samples = PairSamples(episodes, policy.config, random=False)
    assert samples.near == {0: [1], 1: [0], 2: [3], 3: [2]}
    partners = {
        samples.pair(row, torch.Generator().manual_seed(s))["class_b"] for row in (0,) for s in range(8)
    }
    assert partners == {1}  # near_fraction=1: always the other cup


def test_training_separates_behaviours_and_round_trips(tmp_path):
    rng = np.random.default_rng(3)
    policy = small_policy(prefix_fraction=0.0)
    samples = PairSamples(_episodes(rng, per_class=4), policy.config, random=True)
    # the behaviours differ in where the car is: bottom near the valley, top near the goal
    for e in samples.episodes:
        e.channels["motion"][:, 0] = 0.2 + 0.3 * e.behaviour + 0.05 * torch.rand(len(e.channels["motion"]))
    optimizer = torch.optim.Adam(policy.parameters(), lr=3e-3)
    policy.train()
    for _ in range(60):
        loss = policy(samples.get_batch(torch.arange(len(samples))))["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    metrics = policy.evaluate_offline(samples)
    assert metrics["auroc"] > 0.9
    assert metrics["top_separation_std"] > 1
    policy.save_pretrained(tmp_path / "run")
    loaded = load_policy(tmp_path / "run")
    t = trajectory(rng)
    assert loaded.score([t], ["the car reaches the top"]) == pytest.approx(
        policy.score([t], ["the car reaches the top"])
    )
    spread = loaded.predict((t, "the car reaches the top"), samples=16)
    assert spread.samples.shape == (16,) and float(spread.std) > 0  # MC dropout
    assert float(loaded.predict((t, "the car reaches the top")).std) == 0


@pytest.mark.parametrize("motion", [False, True])
def test_image_and_difference_channels_score_and_round_trip(tmp_path, motion):
    torch.manual_seed(0)
    shapes = {"observation.state": [2], "observation.images.overview": [3, 16, 24]}
    config = RewardConfig(
        feature_shapes=shapes,
        channels=[
            "motion=observation.state",
            "speed=d:observation.state",
            "image=observation.images.overview",
        ],
        **{"language_encoder": "learned", "max_length": 40, "model_size": 16, "mlp_hidden": 16},
        image_every=4,
        image_size=[8, 12],
        image_motion=motion,
    )
    policy = RewardPolicy(config, stats=STATS).eval()
    rng = np.random.default_rng(5)

    def raw(steps):
        images = rng.integers(0, 256, (steps, 16, 24, 3), dtype=np.uint8)  # channel-last, as cameras give
        return {
            "observation.state": trajectory(rng, steps)["observation.state"],
            "observation.images.overview": images,
        }

    with pytest.raises(ValueError, match="fit"):
        policy.processor(raw(10))  # difference ranges come from training data first
    policy.processor.fit([raw(30) for _ in range(3)])
    channels = policy.processor(raw(10))
    assert channels["image"].shape == (3, 3, 8, 12) and channels["image"].dtype == torch.uint8
    assert channels["speed"].shape == (10, 2) and 0 <= float(channels["speed"].min()) <= 1
    trajectories = [raw(n) for n in (10, 21)]
    text = "the car reaches the top"
    together = policy.score([trajectories[0], trajectories[1], trajectories[0]], [text, text, "stays"])
    alone = [policy.score([t], [text])[0] for t in trajectories]
    assert together[:2] == pytest.approx(alone, abs=1e-5)  # each distinct image sequence encoded once
    policy.save_pretrained(tmp_path / "run")
    assert load_policy(tmp_path / "run").score(trajectories, [text] * 2) == pytest.approx(
        together[:2], abs=1e-5
    )
    with pytest.raises(ValueError, match="image .* a channel alone"):
        RewardPolicy(
            RewardConfig(
                feature_shapes=shapes, channels=["both=observation.state,observation.images.overview"]
            )
        )


def test_motion_planes_show_what_moved_since_the_trajectorys_first_image():
    frames = torch.zeros(3, 3, 4, 4, dtype=torch.uint8)
    frames[2, 0, 1, 1] = 255  # one pixel turns red in the last frame
    assert torch.equal(frame_planes(frames, 3, motion=False), frames.float() / 255)
    planes = frame_planes(frames, 2, motion=True)  # the last two frames, against the very first
    assert planes.shape == (2, 6, 4, 4)
    assert not planes[0, 3:].any()  # nothing moved yet
    assert planes[1, 3, 1, 1] == 1 and planes[1, 3:].abs().sum() == 1
    frames[0, 0, 1, 1] = 255  # the pixel was red at the start: the later frames show it gone
    assert frame_planes(frames, 2, motion=True)[0, 3, 1, 1] == -1


def test_objects_by_class_give_each_class_its_own_box_dimensions():
    shapes = {"annotation.objects": [10]}  # two slots of (class id, box)
    options = {"language_encoder": "learned", "max_length": 40, "model_size": 16, "mlp_hidden": 16}
    channels = ["objects=c:annotation.objects,d:c:annotation.objects"]
    with pytest.raises(ConfigError, match="set object_classes"):
        RewardConfig(feature_shapes=shapes, channels=channels, **options)
    config = RewardConfig(feature_shapes=shapes, channels=channels, object_classes=3, **options)
    policy = RewardPolicy(config).eval()
    # a scene of class 3 (slot 0) and class 1 (slot 1); class 1 rises in the second frame
    frames = np.array(
        [[3, 0.1, 0.1, 0.3, 0.3, 1, 0.5, 0.5, 0.7, 0.7], [3, 0.1, 0.1, 0.3, 0.3, 1, 0.3, 0.5, 0.5, 0.7]]
    )
    swapped = frames.reshape(2, 2, 5)[:, ::-1].reshape(2, 10)  # the same scene, slots the other way
    policy.processor.fit([{"annotation.objects": frames}])
    values = policy.processor({"annotation.objects": frames})["objects"]
    assert values.shape == (2, 2 * 3 * 4)  # each class's box, then its change
    assert torch.equal(values, policy.processor({"annotation.objects": swapped})["objects"])
    change = values[:, 12:].reshape(2, 3, 4)  # the change of every class's box, frame by frame
    assert not torch.equal(change[0, 0], change[1, 0])  # class 1 moved
    assert torch.equal(change[0, 1:], change[1, 1:])  # class 3 (and the absent class 2) did not
    with pytest.raises(ValueError, match="whole objects annotation"):
        RewardPolicy(config.with_overrides({"channels": '["objects=c:annotation.objects[0:5]"]'}))

    # object_tokens: a token per class (and the class token), the scene's absent class masked out
    tokens = config.with_overrides({"channels": '["objects=c:annotation.objects"]', "object_tokens": "true"})
    policy = RewardPolicy(tokens).eval()
    embedded, valid = policy.model.embed["objects"](
        *pad_sequences([policy.processor({"annotation.objects": frames})["objects"]])
    )
    assert embedded.shape == (1, 4, 16) and valid.tolist() == [[True, True, False, True]]
    rewards = policy.score(
        [{"annotation.objects": frames}, {"annotation.objects": swapped}], ["pick the cup"] * 2
    )
    assert rewards[0] == pytest.approx(rewards[1], abs=1e-6)  # the slots' order does not matter


def test_object_relations_say_how_far_each_object_moved_and_how_near_it_came_to_the_mover():
    boxes = torch.zeros(1, 4, 3, 4)  # (ymin, xmin, ymax, xmax) of 3 classes over 4 steps
    boxes[0, :, 0] = torch.tensor([0.6, 0.55, 0.8, 0.75])  # a bowl, still
    boxes[0, :, 1] = torch.tensor([0.1, 0.1, 0.3, 0.3])  # a bowl, still, far from the cup's path
    cup = torch.tensor([0.4, 0.6, 0.5, 0.7])
    boxes[0, :, 2] = cup + torch.tensor([0.1, 0.0, 0.1, 0.0]) * torch.arange(4.0)[:, None]
    boxes[0, 3, 2] = 9.0  # a padded step: it counts for nothing
    mask = torch.tensor([[True, True, True, False]])
    moved, near = relations(boxes, mask, torch.tensor([[True, True, True]]))[0].T
    assert moved.tolist() == pytest.approx([0, 0, 0.2])  # the cup moved, down the image
    # the mover is 0 from itself; it came within 0.05 of the first bowl
    assert near[2] == 0 and float(near[0]) == pytest.approx(0.05, abs=1e-6)
    assert near[1] > 0.4
    absent = relations(boxes, mask, torch.tensor([[False, True, True]]))[0]
    assert not absent[0].any()


def test_the_tabletop_layout_parses_into_the_researchs_four_channels():
    from mmhub.policies.reward.configuration_reward import RewardConfig as Config

    config = Config().with_overrides(Config.suite_defaults["tabletop"])
    assert list(config.channel_items()) == ["joints", "velocities", "gripper", "image"]
    assert config.episode_fields() == ["subtask", "target", "amount"] and config.output_features == []
    assert "observation.images.overview" in config.windows() and config.prefix_key == ""


def test_bad_inputs_are_refused_with_what_is_wrong():
    policy = small_policy()
    rng = np.random.default_rng(4)
    with pytest.raises(ValueError, match="empty sentence"):
        policy.predict((trajectory(rng), "  "))
    narrow = {**trajectory(rng), "observation.state": np.zeros((24, 1))}
    with pytest.raises(ValueError, match="'observation.state' has 1 dimensions"):
        policy.predict((narrow, "the car reaches the top"))
    with pytest.raises(ConfigError, match="routing must be 3x3"):
        small_policy(routing=[[0, 1], [1, 0]])
    with pytest.raises(ConfigError, match=r"\['action'\] attend to nothing"):
        small_policy(routing=[[0, 1, 1], [1, 0, 0], [0, 0, 0]])
    one = small_policy().config.with_overrides({"channels": '["motion=observation.state"]'})
    assert one.channel_routing() == [[0, 1], [1, 0]]  # the default routing of its own channels
    with pytest.raises(ConfigError, match="must not name a channel 'language'"):
        small_policy(channels=["language=action"])


def test_tile_coder_activates_one_tile_per_tiling():
    coder = TileCoder(tilings=8, tiles=8)
    active = coder(np.array([-0.5, 0.0]))
    assert len(set(active)) == 8 and active.max() < coder.size
    assert not np.array_equal(active, coder(np.array([0.4, 0.05])))


class Corridor:
    """A tiny problem: walk right from -0.5 to 0.5 in steps of 0.1 (reward -1 per step)."""

    def reset(self, seed):
        self.x, self.steps = -0.5, 0
        return np.array([self.x, 0.0]), {}

    def step(self, action):
        self.x, self.steps = float(np.clip(self.x + 0.1 * (action - 1), -1.2, 0.6)), self.steps + 1
        done = self.x >= 0.5 - 1e-9
        return np.array([self.x, 0.0]), -1.0, done, self.steps >= 200, {}


def test_sarsa_lambda_learns_a_tiny_problem():
    agent, env = SarsaLambda(seed=0), Corridor()
    first = agent.episode(env, None, seed=0)["length"]
    for i in range(30):
        agent.episode(env, None, seed=i)
    greedy = agent.episode(env, None, seed=99, learn=False)
    assert greedy["reached"] and greedy["length"] == 10 < first


def test_sarsa_step_size_decays_with_training_episodes_only():
    agent, env = SarsaLambda(seed=0, halving=1.0), Corridor()
    agent.episode(env, None, seed=0, learn=False)  # a test episode changes nothing
    assert agent.learned_episodes == 0 and not agent.weights.any()
    agent.episode(env, None, seed=0)
    once = agent.weights.copy()
    assert agent.learned_episodes == 1 and once.any()
    constant = SarsaLambda(seed=0, halving=0.0)
    constant.episode(env, None, seed=0, learn=False)  # the same draws for the ties
    constant.episode(env, None, seed=0)
    np.testing.assert_array_equal(constant.weights, once)  # the first episode learns at alpha


def test_train_eval_and_rollout_scoring_on_a_mountaincar_collection(mountaincar_dataset, tmp_path):
    from mmhub.evaluation import evaluate, rollout
    from mmhub.training import train

    small = {"language_encoder": "learned", "steps": "6", "eval_every": "3", "batch_size": "4"}
    small.update(model_size="16", mlp_hidden="16", split="[0.5, 0.25, 0.25]")
    reward = train("reward", mountaincar_dataset, tmp_path / "reward", overrides=small, progress=False)
    report = evaluate(reward, tmp_path / "offline", dataset=mountaincar_dataset, progress=False)
    metrics = json.loads((report.parent / "metrics.json").read_text())
    assert "auroc" in metrics["offline"] and metrics["family"] == "reward"

    bc = train(
        "bc",
        mountaincar_dataset,
        tmp_path / "bc",
        overrides={"steps": "2", "eval_every": "2"},
        progress=False,
    )
    (recorded,) = rollout(bc, "mountaincar", 1, progress=False, record=("observation.state",))
    actions = recorded.trajectory["action"]  # BC regresses scores; the car takes the largest push
    assert set(np.unique(actions)) <= {0.0, 1.0} and (actions.sum(1) == 1).all()  # recorded as taken
    scored = evaluate(bc, tmp_path / "rollouts", env="mountaincar", episodes=2, progress=False, reward=reward)
    metrics = json.loads((scored.parent / "metrics.json").read_text())
    assert all(isinstance(r["reward"], float) for r in metrics["rollouts"]) and "reward_auroc" in metrics
    assert (scored.parent / "rollout_rewards.png").stat().st_size > 0
    with pytest.raises(ValueError, match="not a reward model"):
        evaluate(bc, tmp_path / "bad", env="mountaincar", episodes=1, progress=False, reward=bc)
    assert not (tmp_path / "bad").exists()
