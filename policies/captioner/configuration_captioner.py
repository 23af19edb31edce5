"""The captioner (research chapter 5): every hyper-parameter with its default and a one-line reason."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from mmhub.errors import ConfigError
from mmhub.policy import LR_SCHEDULES, PolicyConfig, config_field, one_of

IMAGE = "observation.images.overview"
OBJECTS = "annotation.objects"  # per slot: class id (0 = empty) and normalized box, recorded
JOINTS = "observation.joints"  # both arms' 6 joints and grippers: the 14-d trace
INPUTS = ("both", "images", "joints")  # Table 5.1's rows
ARCHITECTURES = ("attention_gru", "transformer")  # the research's model, or the baseline
PAD, START, END, UNKNOWN = "<pad>", "<soc>", "<eos>", "<unk>"
SPECIAL_WORDS = (PAD, START, END, UNKNOWN)


def describe_vocabulary() -> list[str]:
    from mmhub.envs.describe.language import vocabulary

    return [*SPECIAL_WORDS, *vocabulary()]


def _fraction_below_one(value: float) -> str | None:
    return None if 0 <= value < 1 else f"must be within [0, 1), got {value}"


@dataclass
class CaptionerConfig(PolicyConfig):
    type: ClassVar[str] = "captioner"
    input_features: list[str] = field(default_factory=lambda: [IMAGE, JOINTS])
    # the description is the episode's task, not a feature
    output_features: list[str] = config_field(factory=list, check=lambda value: None)
    # what the captioner reads: both images' regions and the trace, or one of them (Table 5.1)
    inputs: str = config_field("both", check=one_of(INPUTS))
    # "attention_gru": the research's GRU encoder, cross- and self-attention, GRU decoder;
    # "transformer": the baseline, torch.nn.Transformer over the regions and the trace
    architecture: str = config_field("attention_gru", check=one_of(ARCHITECTURES))
    # --- images: regions of the first and the last frame, each its box, class and mean colour:
    # the objects' recorded boxes (`annotation.objects`), or with `detector_run` (a detector trained
    # on describe frames, `mmhub train detector`) its most confident detections and their features
    detector_run: str = ""
    # with the recorded boxes, each object's region in the first image beside its region in the
    # last (one element per object, left to right at the start), so what moved and what it covers
    # after (a bowl's colour under the balls poured into it) is one element's own difference rather
    # than a match the attention would have to find between two unordered sets; false: the
    # research's two sets of regions. A detector's detections carry no identity across the frames:
    # with `detector_run` the regions are never paired
    pair_regions: bool = True
    # each region's mean colour also as its hue, a unit vector (processor_captioner.hue_vector): on
    # the validation split colour 79.6% against 14.8% without it, All 67.3% against 22.4%
    hue: bool = True
    # the regions' colours as the table's white light would show them: each channel scaled by the
    # table's albedo over the table's commonest colour outside every box (von Kries), so that a
    # coloured light (`lighting=random`) does not shift every hue. On the random-light tuning
    # collection colour 85.1% against 74.5% without it, All 77.1% against 68.8%. A config from
    # before the option was trained on the colours as the light shows them: it keeps them
    white_balance: bool = config_field(True, absent=False)
    # the research's model: each word's logit also gets a learned term of the class indicator the
    # region attention rests on at that word, one class -> word map for every task, so that an
    # object seen in one task is named in another (the held-out pairs: the glass in an exchange)
    class_words: bool = False
    regions: int = config_field(25, minimum=1)  # detections per image, the research's 25
    # --- the joint trace: every `trace_stride`-th frame (2.5 Hz: the trace is smooth, and the
    # self-attention's cost per word grows with the square of its length), at most `max_frames`
    trace_stride: int = config_field(8, minimum=1)
    max_frames: int = config_field(400, minimum=2)  # the longest expert task (exchange) is ~300
    # --- language: the describe suite's words, and any other word of the training descriptions
    # (added when a run starts); at most `max_words` generated (the research's 28)
    vocabulary: list[str] = field(default_factory=describe_vocabulary)
    max_words: int = config_field(28, minimum=2)
    # each training step reads one of an episode's sentences at random: its recorded description or
    # one of this many more the suite's templates say of the same features. The wording carries no
    # information about the episode, so a model can no longer lower its loss by remembering which
    # words each training episode's sentence used, only by reading the features from the inputs.
    # 20 on the validation split: All 67.3% against 14.3% without (eval_captioner's no_paraphrases row)
    paraphrases: int = config_field(20, minimum=0)
    beam_width: int = config_field(5, minimum=1)  # the research's beam of five
    # a finished sentence's log-probability is divided by ((5 + length) / 6) ** this (GNMT's length
    # penalty): 0 ranks by probability alone, which prefers sentences that leave features out; 1
    # chosen on the validation split (All 18.4% against 16.3% at 0, parsed 78% against 61%)
    length_penalty: float = config_field(1.0, minimum=0)
    # --- the research's model, scaled from its 1024 units to two CPU cores
    embedding_size: int = config_field(64, minimum=1)  # trainable word embeddings
    hidden_size: int = config_field(128, minimum=1)  # the motion GRU, the decoder GRU, I^e and J^e
    # the inner width of f_C (eq. 5.3); its self-attention costs (elements^2 x this) per word
    attention_size: int = config_field(32, minimum=1)
    # the research's 70% gave validation loss 0.869 and All 14.3% against 0.817 and 16.3% at 30%
    # (600 steps on the first 500-episode collection; scripts/eval_captioner.py's validation table)
    attention_dropout: float = config_field(0.3, check=_fraction_below_one)
    # --- the transformer baseline
    transformer_layers: int = config_field(2, minimum=1)  # encoder and decoder layers each
    transformer_heads: int = config_field(4, minimum=1)
    transformer_dropout: float = config_field(0.1, check=_fraction_below_one)
    # --- optimisation: the research's Adam at 1e-3 and batch 32. Its 25 epochs left the validation
    # loss falling. On the 1,500-episode collection (1,170 successful training episodes), validation
    # split: 4,000 steps with a cosine rate gave All 86.3% (quantity 93.1%) against 73.3% (41.4%)
    # for the previous 1,500 steps at a constant rate
    steps: int = 4000
    lr_schedule: str = config_field("cosine", check=one_of(LR_SCHEDULES))
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.0  # plain Adam, as the research
    eval_every: int = 25

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.hidden_size % self.transformer_heads:
            size, heads = self.hidden_size, self.transformer_heads
            raise ConfigError(f"hidden_size {size} must be a multiple of transformer_heads {heads}")

    @property
    def reads_images(self) -> bool:
        return self.inputs in ("both", "images")

    @property
    def reads_joints(self) -> bool:
        return self.inputs in ("both", "joints")

    @property
    def detected(self) -> bool:
        """Regions from a trained detector rather than the recorded boxes."""
        return bool(self.detector_run)

    @property
    def paired(self) -> bool:
        """Each object's first and last region as one element (recorded boxes only)."""
        return self.pair_regions and not self.detected

    def windows(self) -> dict[str, list[int]]:
        """Current frames only: `select_samples` reads each episode's first and last images and
        boxes and its whole trace from the table itself."""
        keys = [JOINTS] + ([IMAGE] if self.reads_images else [])
        return {key: [0] for key in keys + ([OBJECTS] if self.reads_images and not self.detected else [])}
