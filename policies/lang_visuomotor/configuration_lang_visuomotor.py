"""The language visuomotor policy (research chapter 4): every hyper-parameter with its default and a
one-line reason. Sizes are those of the research's public code unless a comment says otherwise."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from mmhub.errors import ConfigError
from mmhub.policy import LR_SCHEDULES, PolicyConfig, config_field, one_of

STATE, ACTION = "observation.state", "action"
PHASE, TARGET, OBJECTS = "annotation.phase", "annotation.target", "annotation.objects"
IMAGE = "observation.images.overview"
TASK = "task"  # the instruction, per frame in a dataset and per step from the env
# batch keys that `select_samples` adds: each episode's first-frame detections and the attention label
DETECTIONS, ATTENTION_TARGET = "detections", "attention_target"
DETECTION_SOURCES = ("ground_truth", "detector")
# the research's ablations (Table 4.1) and its Full RNN baseline (Table 4.3) are these two switches
ATTENTIONS = ("gated", "feedforward")  # feedforward: one dense layer over all candidates, no attention
CONTROLLERS = ("primitive", "rnn")  # rnn: a 3-layer LSTM that predicts the next configuration


def _below_one(value: float) -> str | None:
    return None if value < 1 else f"must be below 1, got {value}"


def _must_pad(value: bool) -> str | None:
    return None if value else "must be true: a sample is a whole episode, padded to max_length"


@dataclass
class LangVisuomotorConfig(PolicyConfig):
    type: ClassVar[str] = "lang_visuomotor"
    # derived from `detections`: the state, and the ground-truth boxes or the image the detector reads
    input_features: list[str] = field(default_factory=lambda: [STATE, OBJECTS])
    output_features: list[str] = field(default_factory=lambda: [ACTION])
    suite: str = config_field("tabletop", check=one_of(("tabletop",)))  # its classes, slots and camera
    # where the 6 (class, box) candidates come from: "ground_truth" = annotation.objects of the
    # sub-task's first frame (the simulator's boxes); "detector" = `detector_run` on its first image
    detections: str = config_field("ground_truth", check=one_of(DETECTION_SOURCES))
    detector_run: str = ""  # a trained tabletop detector's run folder (needed when detections=detector)
    # --- language: 15 words, frozen GloVe 6B 50-d, one GRU
    max_words: int = config_field(15, minimum=1)  # longer instructions are cut, shorter ones padded
    # row 0: padding/unknown; then the most frequent words. The research's code read 300,000; at
    # 30,000 three training synonyms (azure, bisque, carmine) and two test words (beryl,
    # quadrilateral) are unknown. Chosen on 500 tuning scenes (seeds 2,000,000+, the attention
    # trained alone: issue 13's probe): with test words, the reported setting, 300,000 found the
    # cup 80-84% of the time against 85-95%, as "beryl" is then read as another colour; with
    # training words 100% against 99%. The full 300,000 model on the report's scenes: test words
    # 69.8% / 40.2% (pick / pour), training words 100% / 98.6%
    vocabulary_size: int = config_field(30000, minimum=2)
    sentence_size: int = config_field(32, minimum=1)  # GRU width: the sentence embedding s
    # --- semantic model
    num_classes: int = config_field(23, minimum=1)  # tabletop class ids 1..23 (0 = no object)
    slots: int = config_field(6, minimum=1)  # candidate objects: the top 6 detections
    # how f_i carries the class id: attributes (its kind, colour, size and shape from the suite's
    # class table, 11 values), one_hot (24 values) or scalar (the research's id / 23, one value)
    class_encoding: str = config_field("attributes", check=one_of(("attributes", "one_hot", "scalar")))
    attention_size: int = config_field(64, minimum=1)  # units of the gated tanh attention network
    task_size: int = config_field(32, minimum=1)  # e = ReLU(W[e'; s] + b)
    # gated: the attention above; feedforward (ablation): e' = ReLU(W[f_1..f_6; s]), no attention loss
    attention: str = config_field("gated", check=one_of(ATTENTIONS))
    # --- control model
    robot_state_size: int = config_field(32, minimum=1)  # GRU over the robot state (the text says 7)
    basis_functions: int = config_field(11, minimum=1)  # Gaussian kernels per controlled value
    basis_variance: float = config_field(0.012, above=0)  # exp(-(phi - mu)^2 / (2 * 0.012)), unnormalized
    basis_end: float = config_field(1.01, above=0)  # centres linspace(0, 1.01, 11): the last just past 1
    # how the robot GRU is fed in training: free_running (the research's code) reads the start state
    # and then the joints its own last action commanded, as in acting; teacher_forced reads the
    # demonstrated states, one GRU call and faster, but its closed loop drifts off the demonstration
    # within 30 steps (pick 0/20 on test-word scenes at 3000 steps)
    feedback: str = config_field("free_running", check=one_of(("free_running", "teacher_forced")))
    # what a free-running GRU reads while acting after the first step: command (the joints it
    # commanded last, as in its training) or measured (the arm's joints, as the research's code)
    acting_feedback: str = config_field("command", check=one_of(("command", "measured")))
    phase_hidden: int = config_field(16, minimum=1)  # phase head: dense(16, relu) -> 1 (half the GRU width)
    progression_sizes: list[int] = field(default_factory=lambda: [42, 64])  # Delta: 42, dropout, 64, 1
    dropout: float = config_field(0.25, minimum=0, check=_below_one)  # in Delta; MC dropout in `predict`
    # primitive: the motor primitive above; rnn (ablation; with feedforward attention the research's
    # "Full RNN" baseline): an LSTM over [e; r_0; state] predicting the next joint targets directly,
    # trained on the trajectory loss (and the attention's) only
    controller: str = config_field("primitive", check=one_of(CONTROLLERS))
    rnn_size: int = config_field(64, minimum=1)  # width of each of its three LSTM layers
    # --- samples: one per episode (sub-task), padded to a fixed length with a mask
    max_length: int = config_field(300, minimum=2)  # the suite's step limit: every demonstrated sub-task fits
    pad_windows: bool = config_field(True, check=_must_pad)  # shorter episodes padded, steps masked
    # --- losses (research weights; 0 switches one off, for ablations)
    attention_weight: float = config_field(1.0, minimum=0)  # cross-entropy of a against the target slot
    trajectory_weight: float = config_field(5.0, minimum=0)  # per-DoF weighted MSE of the actions
    # MSE of phi against annotation.phase; the research's 1 left the phase flat at 0.5 (the
    # trajectory loss pulls it there); 20 brings the validation phase MSE from 0.07 to 0.001
    phase_weight: float = config_field(20.0, minimum=0)
    smoothness_weight: float = config_field(50.0, minimum=0)  # mean squared change of W between steps
    progression_weight: float = config_field(14.0, minimum=0)  # MSE of Delta against length / max_length
    # beyond the research: W_t's far future, each `future_stride`-th step's weights read at the
    # demonstrated phases of every later step against the demonstrated actions there (the per-DoF
    # weighted MSE); reported always, trained when the weight is above 0
    future_weight: float = config_field(0.0, minimum=0)
    future_stride: int = config_field(10, minimum=1)
    # per action value (6 joints, gripper); the research's for its 7-DoF arm, the last its gripper
    dof_weights: list[float] = config_field(factory=lambda: [3.0, 3.0, 3.0, 1.0, 0.5, 1.0, 0.1])
    # --- optimisation (the research's Adam, 1e-4, batch 16)
    # lr chosen on the validation split of a 196-episode collection (outputs of 1000-step pilots):
    # 1e-4 had not started to learn the attention or the phase by step 1000; 1e-3 had. Steps and
    # schedule chosen closed loop on tuning seeds 2,000,000+ (20 picks, 20 pours, test words; the
    # 2000-episode collection, free running): cosine over 10000 steps 18/20 and 10/20, constant
    # (its best validation loss, at step 5600 of 6500) 17/20 and 8/20; 3000 constant steps 5/10 picks
    steps: int = 10000
    batch_size: int = 16
    lr: float = 1e-3
    lr_schedule: str = config_field("cosine", check=one_of(LR_SCHEDULES))
    weight_decay: float = 0.0  # AdamW without decay is Adam
    eval_every: int = 200

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.detections == "detector" and not self.detector_run:
            raise ConfigError("detections=detector needs detector_run, the folder of a trained detector")
        if len(self.progression_sizes) != 2 or min(self.progression_sizes) < 1:
            raise ConfigError(f"progression_sizes must be two positive widths, got {self.progression_sizes}")
        # the env renders the overview camera only for a policy that reads it
        self.input_features = [STATE, IMAGE if self.detections == "detector" else OBJECTS]

    def windows(self) -> dict[str, list[int]]:
        """A sample is an episode's first frame with windows over the whole episode (`select_samples`
        keeps only first frames); the detections and the target are read at that first frame."""
        episode = list(range(self.max_length))
        return {STATE: episode, ACTION: episode, PHASE: episode, OBJECTS: [0], TARGET: [0]}
