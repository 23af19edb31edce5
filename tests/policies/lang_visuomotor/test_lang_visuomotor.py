import json
from pathlib import Path

import numpy as np
import pytest
import torch
from mmhub.policies.lang_visuomotor.configuration_lang_visuomotor import (
    ACTION,
    IMAGE,
    OBJECTS,
    PHASE,
    STATE,
    TARGET,
    LangVisuomotorConfig,
)
from mmhub.policies.lang_visuomotor.modeling_lang_visuomotor import LangVisuomotorPolicy
from mmhub.policies.lang_visuomotor.processor_lang_visuomotor import (
    encode_instruction,
    gaussian_basis,
    glove,
    instruction_words,
)

from mmhub.datasets.loading import EpisodeBounds, WindowedDataset
from mmhub.errors import CheckpointError, ConfigError, DatasetError
from mmhub.policy import CONFIG_NAME, load_policy

SHAPES = {STATE: [7], ACTION: [7], PHASE: [1], OBJECTS: [30], TARGET: [1]}
LENGTH = 12  # max_length of the small policies: short episodes keep the tests fast
# GloVe words naming tabletop classes (round bowls of each colour, the red and blue cups)
NAMED = {"yellow": 1, "red": 3, "green": 5, "blue": 7, "pink": 9, "cobalt": 23}
H, W = 32, 48  # image size of the small detector


@pytest.fixture(autouse=True)
def one_thread(one_torch_thread):
    """Every test here on one torch thread (`one_torch_thread`)."""


def small_policy(**overrides) -> LangVisuomotorPolicy:
    torch.manual_seed(0)
    stats = {k: {"mean": np.zeros(s), "std": np.ones(s)} for k, s in SHAPES.items()}
    config = LangVisuomotorConfig(feature_shapes=SHAPES, max_length=LENGTH, **overrides)
    return LangVisuomotorPolicy(config, stats=stats)


def scene(rng: np.random.Generator) -> tuple[np.ndarray, int, str]:
    """4-6 of the named classes in random slots with random boxes, the rest empty; a target slot and
    an instruction that names its class by colour."""
    objects = np.zeros((6, 5), np.float32)
    count = int(rng.integers(4, 7))
    words = rng.choice(list(NAMED), count, replace=False)
    for slot, word in zip(rng.choice(6, count, replace=False), words, strict=True):
        y, x = rng.uniform(0, 0.8, 2)
        objects[slot] = (NAMED[word], y, x, y + 0.15, x + 0.15)
    target = int(rng.choice(np.flatnonzero(objects[:, 0])))
    word = next(w for w, c in NAMED.items() if c == objects[target, 0])
    return objects.reshape(-1), target, f"Pour some into the {word} bowl."


def episode_batch(rng: np.random.Generator, n: int, lengths: list[int] | None = None) -> dict:
    """n synthetic whole-episode samples as `select_samples` batches them (ground-truth detections)."""
    lengths = lengths or [int(rng.integers(LENGTH // 2, LENGTH + 1)) for _ in range(n)]
    scenes = [scene(rng) for _ in range(n)]
    steps = torch.arange(LENGTH)
    phase = torch.stack([(steps / (k - 1)).clamp(max=1) for k in lengths])[..., None]
    pad = steps[None] >= torch.tensor(lengths)[:, None]
    return {
        STATE: torch.from_numpy(rng.standard_normal((n, LENGTH, 7), np.float32)),
        ACTION: torch.from_numpy(rng.standard_normal((n, LENGTH, 7), np.float32)),
        PHASE: phase,
        f"{STATE}_is_pad": pad,
        OBJECTS: torch.from_numpy(np.stack([s[0] for s in scenes])),
        TARGET: torch.tensor([[s[1]] for s in scenes]),
        "task": [s[2] for s in scenes],
        "index": torch.arange(n),
    }


def observation(rng: np.random.Generator, task: str = "pick up the red cup") -> dict:
    objects, _, _ = scene(rng)
    return {STATE: rng.standard_normal(7).astype(np.float32), OBJECTS: objects, "task": task}


# --- language --------------------------------------------------------------------------------------
def test_instructions_are_lower_cased_stripped_padded_and_cut_to_fifteen_words():
    vocabulary, matrix = glove(30000)
    assert matrix.shape == (30000, 50) and not matrix[0].any()
    assert vocabulary["the"] == 1 and matrix[1].abs().sum() > 0  # the package's rows in order, from row 1
    assert (
        instruction_words("Pick up the RED cup, please!\n(now)") == "pick up the red cup please now".split()
    )
    encoded = encode_instruction("Pour a little into the blorptastic bowl", vocabulary, 15)
    assert encoded.length == 7 and encoded.unknown == ("blorptastic",)
    assert encoded.rows[5] == 0 and encoded.rows[7:] == (0,) * 8  # unknown word and padding: row 0
    assert encoded.rows[:2] == (vocabulary["pour"], vocabulary["a"])
    long = encode_instruction(" ".join(["red"] * 20 + ["cup"]), vocabulary, 15)
    assert long.length == 15 and long.rows == (vocabulary["red"],) * 15


@pytest.mark.parametrize(
    ("text", "message"),
    [("", "empty instruction"), ("?! 42", "empty instruction"), ("blorp zzqx", "only words outside")],
)
def test_unusable_instructions_are_refused_by_name(text, message):
    policy = small_policy()
    with pytest.raises(ValueError, match=message):
        policy.predict(observation(np.random.default_rng(0), task=text))


# --- the motor primitive -------------------------------------------------------------------------
def test_the_basis_is_eleven_unnormalized_gaussians_and_the_action_is_psi_of_phi_times_w():
    policy = small_policy(feedback="teacher_forced")  # its GRU outputs are one call on the states
    torch.testing.assert_close(policy.centres, torch.linspace(0, 1.01, 11))
    basis = gaussian_basis(policy.centres, policy.centres, 0.012)
    assert basis.shape == (11, 11)
    torch.testing.assert_close(basis.diagonal(), torch.ones(11))  # each kernel is 1 at its centre
    assert gaussian_basis(torch.tensor([0.5]), policy.centres, 0.012).sum() > 1.5  # not normalized
    batch = episode_batch(np.random.default_rng(0), 3, lengths=[LENGTH, 7, 9])
    out = policy.rollout(batch)
    assert out.weights.shape == (3, LENGTH, 7, 11) and out.phase.shape == (3, LENGTH)
    psi = gaussian_basis(out.phase, policy.centres, 0.012)
    torch.testing.assert_close(out.actions, torch.einsum("btk,btdk->btd", psi, out.weights))
    step = out.phase - policy.control.primitive(*_task_and_robot(policy, batch))[1]
    torch.testing.assert_close(step, (1 / (LENGTH * out.progression))[:, None].expand(-1, LENGTH))
    shorter = {k: v[1:] for k, v in batch.items()}  # its longest episode has 9 steps: only those run
    assert policy.rollout(shorter).actions.shape == (2, 9, 7)


def _task_and_robot(policy, batch):
    """The task embedding and robot GRU outputs of `batch`, the way a teacher-forced rollout makes them."""
    instructions = [policy.instruction(t) for t in batch["task"]]
    detections = batch[OBJECTS].reshape(len(instructions), 6, 5)
    task, _ = policy.task_embedding(instructions, detections, batch[STATE][:, 0])
    robot, _ = policy.control.robot(policy.processor.state(batch[STATE]))
    return task[:, None].expand(-1, LENGTH, -1), robot


@pytest.mark.parametrize("controller", ["primitive", "rnn"])
def test_free_running_training_feeds_the_controller_the_joints_its_own_actions_commanded(controller):
    batch = episode_batch(np.random.default_rng(0), 3, lengths=[LENGTH] * 3)
    joints_moved, gripper_moved = dict(batch), dict(batch)
    joints_moved[STATE] = batch[STATE].clone()
    joints_moved[STATE][:, 1:, :6] += 1.0  # demonstrated joints after the start
    gripper_moved[STATE] = batch[STATE].clone()
    gripper_moved[STATE][:, 1:, 6] += 1.0  # the measured gripper opening, which it does read
    free = small_policy(controller=controller).eval()
    actions = free.rollout(batch).actions
    torch.testing.assert_close(free.rollout(joints_moved).actions, actions)
    assert not torch.allclose(free.rollout(gripper_moved).actions[:, 1:], actions[:, 1:])
    teacher = small_policy(controller=controller, feedback="teacher_forced").eval()
    fed_demonstration = teacher.rollout(joints_moved).actions[:, 1:]
    assert not torch.allclose(fed_demonstration, teacher.rollout(batch).actions[:, 1:])


@pytest.mark.parametrize("controller", ["primitive", "rnn"])
@pytest.mark.parametrize(("acting", "same"), [("command", True), ("measured", False)])
def test_acting_feeds_the_controller_the_last_command_or_the_measured_joints(acting, same, controller):
    policy = small_policy(acting_feedback=acting, controller=controller)
    rng = np.random.default_rng(0)
    first, second = observation(rng), observation(rng)
    second[OBJECTS] = first[OBJECTS]
    moved = {**second, STATE: second[STATE] + np.array([1, 1, 1, 1, 1, 1, 0], np.float32)}
    actions = []
    for later in (second, moved):
        policy.reset()
        policy.select_action(first)
        actions.append(policy.select_action(later))
    assert np.allclose(*actions) == same


def test_losses_ignore_padding_and_a_zero_weight_switches_one_off():
    policy = small_policy(trajectory_weight=0.0)
    policy.eval()
    batch = episode_batch(np.random.default_rng(1), 4, lengths=[5, 8, LENGTH, 6])
    losses = policy(batch)
    expected = sum(
        weight * losses[name]
        for name, weight in [("attention", 1), ("phase", 20), ("smoothness", 50), ("progression", 14)]
    )
    torch.testing.assert_close(losses["loss"], expected)
    assert losses["trajectory"] > 0  # still reported
    padded = dict(batch)
    pad = batch[f"{STATE}_is_pad"]
    padded[ACTION] = torch.where(pad[..., None], 100.0, batch[ACTION])
    padded[PHASE] = torch.where(pad[..., None], -5.0, batch[PHASE])
    for name, value in policy(padded).items():
        torch.testing.assert_close(value, losses[name], msg=name)
    rollout = policy.rollout(batch)
    lengths = torch.tensor([5, 8, LENGTH, 6]) / LENGTH
    torch.testing.assert_close(losses["progression"], ((rollout.progression - lengths) ** 2).mean())


def test_the_future_loss_reads_each_strideth_primitive_at_the_later_demonstrated_phases():
    policy = small_policy(future_stride=4).eval()
    batch = episode_batch(np.random.default_rng(2), 3, lengths=[5, LENGTH, 9])
    with torch.no_grad():
        rollout = policy.rollout(batch)
    demonstrated = policy.processor.action(batch[ACTION])
    errors, counts = 0.0, 0
    for b, length in enumerate([5, LENGTH, 9]):
        for t in range(0, LENGTH, 4):
            for s in range(t, length):  # none for a start in the padding
                action = policy.primitive_actions(rollout.weights[b, t], batch[PHASE][b, s, 0])
                errors += float(((action - demonstrated[b, s]) ** 2 * policy.dof_weights).mean())
                counts += 1
    losses = policy(batch)
    assert float(losses["future"]) == pytest.approx(errors / counts, rel=1e-5)
    assert float(small_policy(future_stride=4, future_weight=2.0).eval()(batch)["loss"]) == pytest.approx(
        float(losses["loss"] + 2.0 * losses["future"]), rel=1e-5
    )


def test_attention_learns_to_pick_the_slot_the_instruction_names():
    policy = small_policy(
        trajectory_weight=0.0, phase_weight=0.0, smoothness_weight=0.0, progression_weight=0.0
    )
    optimizer = torch.optim.Adam(policy.parameters(), lr=3e-2)
    rng = np.random.default_rng(0)
    policy.train()
    for _ in range(250):
        loss = policy(episode_batch(rng, 32))["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    policy.eval()
    held_out = policy(episode_batch(np.random.default_rng(7), 200))
    assert held_out["attention_accuracy"] >= 0.95
    obs = observation(np.random.default_rng(3), task="Pick up the cobalt cup")
    classes = obs[OBJECTS][::5]
    classes[classes == NAMED["cobalt"]] = NAMED["yellow"]  # no other slot holds a blue cup
    obs[OBJECTS][:5] = (NAMED["cobalt"], 0.1, 0.1, 0.2, 0.2)  # slot 0 holds the named cup
    obs[OBJECTS][25:] = 0  # slot 5 stays empty
    attention = policy.predict(obs).extras["attention"]
    assert int(attention.argmax()) == 0 and float(attention[5]) == 0.0
    torch.testing.assert_close(attention.sum(), torch.tensor(1.0))


# --- acting ----------------------------------------------------------------------------------------
def test_monte_carlo_predict_gives_the_action_spread_and_the_future_trajectory():
    policy = small_policy()
    obs = observation(np.random.default_rng(0), task="pour all of it into the zzqx bowl")
    prediction = policy.predict(obs, samples=32)
    assert prediction.mean.shape == (7,) and prediction.samples.shape == (32, 7)
    assert (prediction.std > 0).all()
    extras = prediction.extras
    future, spread, phases = extras["trajectory_mean"], extras["trajectory_std"], extras["trajectory_phase"]
    assert future.ndim == 2 and future.shape[1] == 7 and spread.shape == future.shape
    assert spread.max() > 0
    assert (phases.diff() >= 0).all() and float(phases[-1]) == pytest.approx(1.0)
    assert 0 < extras["phase_std"] and 0 < extras["progression"] < 1
    assert extras["unknown_words"] == 1 and extras["unknown"] == ["zzqx"]
    assert extras["attention"].shape == (6,) and extras["detections"].shape == (6, 5)
    policy.reset()
    single = policy.predict(obs)
    assert not single.std.any()  # one copy: dropout off, no spread
    torch.testing.assert_close(single.extras["trajectory_mean"][0], single.mean)  # the trajectory starts here


def test_the_recurrent_state_carries_over_steps_and_reset_starts_again():
    policy = small_policy()
    rng = np.random.default_rng(0)
    steps = [observation(rng) for _ in range(4)]
    for obs in steps[1:]:
        obs[OBJECTS] = steps[0][OBJECTS]
    first = [policy.select_action(obs) for obs in steps]
    policy.reset()
    again = [policy.select_action(obs) for obs in steps]
    np.testing.assert_array_equal(np.stack(first), np.stack(again))
    policy.reset()
    fresh = policy.select_action(steps[2])  # the same observation, without the steps before it
    assert not np.allclose(fresh, first[2])


def test_a_safetensors_round_trip_acts_identically(tmp_path):
    policy = small_policy()
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    rng = np.random.default_rng(0)
    for _ in range(3):  # weights away from their initial values
        loss = policy(episode_batch(rng, 8))["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    steps = [observation(rng, task="lift the blue cup") for _ in range(5)]
    policy.reset()
    before = [policy.select_action(obs) for obs in steps]
    policy.save_pretrained(tmp_path)
    loaded = load_policy(tmp_path)
    assert isinstance(loaded, LangVisuomotorPolicy) and loaded.config == policy.config
    after = [loaded.select_action(obs) for obs in steps]
    np.testing.assert_array_equal(np.stack(after), np.stack(before))


@pytest.mark.parametrize(
    "variant",
    [
        {"attention": "feedforward"},  # Table 4.1: attention replaced by a dense layer
        {"controller": "rnn"},  # Table 4.1: the RNN controller
        {"attention": "feedforward", "controller": "rnn"},  # Table 4.3: the Full RNN baseline
    ],
)
def test_the_ablations_and_the_full_rnn_baseline_train_and_act(tmp_path, variant):
    policy = small_policy(**variant)
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    batch = episode_batch(np.random.default_rng(0), 8)
    policy.train()
    losses = []
    for _ in range(30):
        out = policy(batch)
        optimizer.zero_grad()
        out["loss"].backward()
        optimizer.step()
        losses.append(float(out["loss"].detach()))
    assert losses[-1] < 0.8 * losses[0]
    if variant.get("controller") == "rnn":  # no primitive: only the trajectory loss (and attention's)
        assert "phase" not in out and "progression" not in out
    if variant.get("attention") == "feedforward":
        assert "attention" not in out
    obs = observation(np.random.default_rng(1))
    policy.reset()
    prediction = policy.predict(obs, samples=4)
    assert prediction.mean.shape == (7,) and prediction.samples.shape == (4, 7)
    attention = prediction.extras["attention"]
    torch.testing.assert_close(attention.sum(), torch.tensor(1.0))
    steps = [observation(np.random.default_rng(2)) for _ in range(3)]
    policy.reset()
    before = [policy.select_action(o) for o in steps]
    policy.save_pretrained(tmp_path)
    loaded = load_policy(tmp_path)
    np.testing.assert_array_equal(np.stack([loaded.select_action(o) for o in steps]), np.stack(before))


# --- bad input -------------------------------------------------------------------------------------
def test_a_state_of_another_shape_is_refused():
    obs = observation(np.random.default_rng(0))
    obs[STATE] = np.zeros(14, np.float32)
    with pytest.raises(ValueError, match=r"observation.state must be \(7,\) finite values"):
        small_policy().predict(obs)


def test_a_checkpoint_for_another_suite_is_refused(tmp_path):
    small_policy().save_pretrained(tmp_path)
    config = json.loads((tmp_path / CONFIG_NAME).read_text())
    (tmp_path / CONFIG_NAME).write_text(json.dumps({**config, "suite": "slip"}))
    with pytest.raises(CheckpointError, match="suite must be one of tabletop, got 'slip'"):
        load_policy(tmp_path)


def small_detector(root: Path, suite: str = "tabletop", image_hw: tuple[int, int] = (H, W)) -> Path:
    """An untrained detector run that calls every peak an object (score threshold 0)."""
    from mmhub.policies.detector.configuration_detector import LABELS, DetectorConfig
    from mmhub.policies.detector.modeling_detector import DetectorPolicy

    torch.manual_seed(0)
    config = DetectorConfig(
        feature_shapes={IMAGE: [3, *image_hw], LABELS: [30]},
        channels=[4, 4, 4],
        feature_dim=4,
        head_dim=4,
        score_threshold=0.0,
    )
    DetectorPolicy(config).save_pretrained(root)
    (root / "run.json").write_text(json.dumps({"family": "detector", "suite": suite}))
    return root


def test_the_detector_runs_once_per_subtask_and_refuses_an_image_of_another_size(tmp_path):
    with pytest.raises(ConfigError, match="needs detector_run"):
        small_policy(detections="detector")
    policy = small_policy(detections="detector", detector_run=str(small_detector(tmp_path / "detector")))
    assert policy.config.input_features == [STATE, IMAGE]  # so the env renders the overview camera
    calls = []
    detect = policy.detector.predict
    policy.detector.predict = lambda obs, **kw: calls.append(1) or detect(obs, **kw)
    rng = np.random.default_rng(0)
    obs = {STATE: np.zeros(7, np.float32), IMAGE: rng.integers(0, 256, (H, W, 3), dtype=np.uint8)}
    for _ in range(3):
        prediction = policy.predict({**obs, "task": "pick up the red cup"})
    assert len(calls) == 1 and prediction.extras["detections"].shape == (6, 5)
    policy.predict({**obs, "task": "pour everything into the pink bowl"})  # the next sub-task
    assert len(calls) == 2
    policy.reset()
    wrong = {**obs, IMAGE: np.zeros((H + 8, W, 3), np.uint8), "task": "pick up the red cup"}
    with pytest.raises(ValueError, match=f"trained on {H}x{W} RGB images"):
        policy.predict(wrong)


def test_a_detector_run_of_another_suite_or_family_is_refused(tmp_path):
    policy = small_policy(detections="detector", detector_run=str(small_detector(tmp_path / "d", "slip")))
    with pytest.raises(CheckpointError, match="trained on suite 'slip', not 'tabletop'"):
        _ = policy.detector
    small_policy().save_pretrained(tmp_path / "not_a_detector")
    policy = small_policy(detections="detector", detector_run=str(tmp_path / "not_a_detector"))
    with pytest.raises(CheckpointError, match="holds a lang_visuomotor policy, not a detector"):
        _ = policy.detector


# --- samples: one per episode ----------------------------------------------------------------------
class EpisodeTable:
    """The parts of `FrameTable` that `WindowedDataset` and `select_samples` read, for synthetic
    episodes of the given lengths (no dataset on disk)."""

    def __init__(self, lengths: list[int], tasks: list[str], suite: str = "tabletop") -> None:
        rng = np.random.default_rng(0)
        self.root, self.suite, self.video_keys = Path("synthetic"), suite, []
        ends = np.cumsum(lengths)
        self.bounds = EpisodeBounds(ends - np.asarray(lengths), ends)
        episode = np.repeat(np.arange(len(lengths)), lengths)
        frame = np.concatenate([np.arange(n) for n in lengths])
        objects = np.concatenate([np.repeat(scene(rng)[0][None], n, 0) for n in lengths])
        objects[frame > 0, 0] = 0  # later frames differ: only the first frame's boxes may be used
        self.columns = {
            "episode_index": torch.from_numpy(episode)[:, None],
            "frame_index": torch.from_numpy(frame)[:, None],
            "task_index": torch.from_numpy(episode)[:, None],
            STATE: torch.randn(len(frame), 7),
            ACTION: torch.randn(len(frame), 7),
            PHASE: torch.from_numpy(np.concatenate([np.linspace(0, 1, n) for n in lengths]))[:, None].float(),
            OBJECTS: torch.from_numpy(objects),
            TARGET: torch.from_numpy(rng.integers(0, 6, (len(frame), 1))),
        }
        self.tasks = dict(enumerate(tasks))

    @property
    def num_episodes(self) -> int:
        return len(self.bounds.start)

    def episode_frames(self, episode: int) -> range:
        return range(int(self.bounds.start[episode]), int(self.bounds.end[episode]))

    def task(self, frame: int) -> str:
        return self.tasks[int(self.columns["task_index"][frame])]


def windows(policy, table) -> WindowedDataset:
    return WindowedDataset(table, policy.config.windows(), pad=policy.config.pad_windows)


def test_select_samples_makes_one_padded_sample_per_episode_from_its_first_frame():
    policy = small_policy()
    table = EpisodeTable([5, LENGTH, 9], ["pick up the red cup", "pour some into the green bowl", "grab it"])
    samples = policy.select_samples(windows(policy, table), "train")
    assert len(samples) == 3
    batch = samples.get_batch(torch.arange(3))
    assert batch[STATE].shape == (3, LENGTH, 7) and batch["task"][1] == "pour some into the green bowl"
    assert (~batch[f"{STATE}_is_pad"]).sum(1).tolist() == [5, LENGTH, 9]
    torch.testing.assert_close(batch[STATE][0, :5], table.columns[STATE][:5])
    first = table.columns[OBJECTS][table.bounds.start].reshape(3, 6, 5)
    torch.testing.assert_close(batch["detections"], first)
    assert batch["attention_target"].tolist() == table.columns[TARGET][table.bounds.start, 0].tolist()
    losses = policy(batch)  # a training step runs on them
    assert torch.isfinite(losses["loss"])


def test_select_samples_refuses_long_episodes_unusable_instructions_and_other_suites():
    policy = small_policy()
    long = EpisodeTable([5, LENGTH + 3], ["pick up the red cup"] * 2)
    with pytest.raises(
        DatasetError, match=rf"episodes \[1\] are longer than max_length={LENGTH}.*max_length=15"
    ):
        policy.select_samples(windows(policy, long), "train")
    unknown = EpisodeTable([5, 6], ["pick up the red cup", "zzqx blorp"])
    with pytest.raises(DatasetError, match="episode 1: instruction 'zzqx blorp' has only words outside"):
        policy.select_samples(windows(policy, unknown), "train")
    other = EpisodeTable([5], ["pick up the red cup"], suite="slip")
    with pytest.raises(DatasetError, match="is for suite 'tabletop'; synthetic is a 'slip' dataset"):
        policy.select_samples(windows(policy, other), "train")
    with pytest.raises(ConfigError, match="pad_windows must be true"):
        small_policy(pad_windows=False)


# --- end to end: the common training loop on a recorded tabletop dataset --------------------------
@pytest.mark.slow
@pytest.mark.parametrize("detections", ["ground_truth", "detector"])
def test_mmhub_train_and_eval_run_on_a_recorded_tabletop_dataset(tmp_path, frame_factory, detections):
    from mmhub.envs.tabletop.suite import IMAGE_SIZE, SCHEMA

    from mmhub.datasets.recorder import DatasetRecorder
    from mmhub.evaluation import evaluate
    from mmhub.suite import Episode
    from mmhub.training import train

    rng = np.random.default_rng(0)
    recorder = DatasetRecorder(tmp_path / "ds", SCHEMA)
    for seed, length in enumerate([6, 9, 7, 8]):
        objects, target, task = scene(rng)
        frames = []
        for i in range(length):
            frame = frame_factory(SCHEMA, rng, task)
            frame.update(
                {OBJECTS: objects, TARGET: np.array([target]), PHASE: np.float32([i / (length - 1)])}
            )
            frames.append(frame)
        meta = {"seed": seed, "subtask": "pour", "teaching_modality": "scripted", "expert_success": True}
        recorder.append(Episode(frames, meta))
    overrides = {"steps": "4", "eval_every": "2", "max_length": "10"}
    if detections == "detector":
        # a detector of the suite's camera size, so the first frames are decoded from the video
        detector = small_detector(tmp_path / "detector", image_hw=IMAGE_SIZE)
        overrides |= {"detections": "detector", "detector_run": str(detector)}
    run = train("lang_visuomotor", tmp_path / "ds", tmp_path / "run", overrides=overrides, progress=False)
    evaluate(run, tmp_path / "eval", dataset=tmp_path / "ds", progress=False)
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert np.isfinite(metrics["offline"]["loss"]) and "attention" in metrics["offline"]
    policy = load_policy(run)
    obs = {STATE: np.zeros(7, np.float32), OBJECTS: objects, "task": task}
    obs[IMAGE] = rng.integers(0, 256, (*IMAGE_SIZE, 3), dtype=np.uint8)
    assert policy.select_action(obs).shape == (7,)
