"""The language-conditioned reward model (research chapter 6): R(trajectory, sentence) -> a scalar,
every hyper-parameter with its default and a one-line reason."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from typing import ClassVar

from mmhub.errors import ConfigError
from mmhub.policy import PolicyConfig, config_field, one_of

LANGUAGE = "language"  # channel 0 is always the sentence
TASK = "task"
LANGUAGE_ENCODERS = ("minilm", "learned")
LOSSES = ("contrastive", "symmetric", "mse")
IMAGE_POOLING = ("grid", "max")
# "feature" or "feature[a:b]" (a slice of its dimensions); "d:" before it: its frame-to-frame
# difference (joint velocities from joint positions); "c:": an objects annotation (per slot a class
# id, then its box) laid out by class, so that a dimension means one object class's box; an image
# or video feature is a channel alone
CHANNEL_ITEM = re.compile(
    r"^(?P<delta>d:)?(?P<by_class>c:)?(?P<key>[A-Za-z0-9_.]+)(\[(?P<start>\d+):(?P<stop>\d+)\])?$"
)
EPISODE = "episode:"  # behaviour_key "episode:a,b": the episode records' fields a and b together


def parse_channels(value: list[str]) -> dict[str, list[str]]:
    """["name=feature,feature[a:b]", ...] -> {name: [items]}, in order (a list, not a JSON object:
    config.json is written with sorted keys, and the order of the channels is the routing's)."""
    channels = {}
    for entry in value:
        name, _, items = entry.partition("=")
        channels[name.strip()] = [i.strip() for i in items.split(",") if i.strip()]
    return channels


def _channels(value: list[str]) -> str | None:
    if not value:
        return "must name at least one trajectory channel"
    if any("=" not in entry for entry in value):
        return f"entries are 'name=feature,feature[a:b]', got {value}"
    parsed = parse_channels(value)
    if len(parsed) != len(value):
        return f"names a channel twice: {value}"
    for name, items in parsed.items():
        if not name:
            return f"has a channel without a name: {value}"
        if name == LANGUAGE:
            return f"must not name a channel {LANGUAGE!r}: channel 0 is always the sentence"
        if not items:
            return f"channel {name!r} has no feature"
        bad = [item for item in items if not CHANNEL_ITEM.match(item)]
        if bad:
            return (
                f"channel {name!r}: {bad} are not 'feature', 'feature[a:b]', 'd:feature[a:b]' or "
                "'[d:]c:feature'"
            )
    return None


def episode_fields(behaviour_key: str) -> list[str]:
    """The episode-record fields an "episode:a,b" behaviour key names, or [] for a per-frame feature."""
    if not behaviour_key.startswith(EPISODE):
        return []
    return [f.strip() for f in behaviour_key[len(EPISODE) :].split(",") if f.strip()]


def _behaviour_key(value: str) -> str | None:
    if value.startswith(EPISODE) and not episode_fields(value):
        return f"'{EPISODE}' must name the episode fields the behaviour is made of, got {value!r}"
    return None if value else "must name a per-frame feature or 'episode:field,field'"


def _fraction(value: float) -> str | None:
    return None if 0 <= value <= 1 else f"must be within [0, 1], got {value}"


# the research's tabletop state (section 6.4.3): joints, joint velocities, gripper, overview image;
# a behaviour is what the instruction asks (sub-task, target object, amount); no per-frame labels
TABLETOP = {
    "channels": json.dumps(
        [
            "joints=observation.state[0:6]",
            "velocities=d:observation.state[0:6]",
            "gripper=observation.state[6:7]",
            "image=observation.images.overview",
        ]
    ),
    "behaviour_key": EPISODE + "subtask,target,amount",
    "prefix_key": "",
    "behaviour_names": "[]",
    # chosen on validation episodes of the 2,000-episode collection (scripts/eval_reward.py
    # --tabletop): the max-pooled image beside its motion, the symmetric loss, half the pairs one
    # field apart, mean aspect AUROC 0.757; the max-pooled image alone 0.756, the grid 0.745, grid
    # and near pairs 0.751, with motion 0.746, and the symmetric loss 0.739 (within the noise of
    # 300 episodes: no candidate tells shape or picking apart)
    "image_pooling": "max",
    "image_motion": "true",
    "loss": "symmetric",
    "near_fraction": "0.5",
}


@dataclass
class RewardConfig(PolicyConfig):
    type: ClassVar[str] = "reward"
    suite_defaults: ClassVar[dict[str, dict[str, str]]] = {"tabletop": TABLETOP}
    # the per-frame behaviour feature, or none when the behaviour comes from the episode records
    output_features: list[str] = config_field(factory=list, check=lambda value: None)
    # --- inputs: the sentence (channel 0) and the trajectory split into semantic channels, each
    # dimension normalized to [0, 1] with the dataset's min and max
    channels: list[str] = config_field(
        factory=lambda: ["motion=observation.state", "action=action"], check=_channels
    )
    # routing[i][j] = 1: channel i (0 = language, then `channels` in order) attends to channel j;
    # empty = the default: the sentence attends to every trajectory channel and each of them to the
    # sentence (the research: "language should attend to the robot's motion")
    routing: list[list[int]] = field(default_factory=list)
    # the class of an episode (pairs are of different classes): a per-frame feature's last value, or
    # "episode:field,field" - the combination of the episode records' fields (tabletop:
    # "episode:subtask,target,amount")
    behaviour_key: str = config_field("annotation.behaviour", check=_behaviour_key)
    # per-frame class of the trajectory so far; "" trains on whole episodes only
    prefix_key: str = "annotation.behaviour_so_far"
    # share of training trajectories cut to a random prefix (labelled with its class so far), so that
    # the reward of an unfinished episode means something (the Sarsa(lambda) agent scores every step)
    prefix_fraction: float = config_field(0.5, check=_fraction)
    min_prefix: int = config_field(10, minimum=1)  # shortest prefix trained on (frames)
    # with a behaviour of episode fields: share of pairs whose partner differs in exactly one field
    # (same bowl, other amount; another cup), the rest drawn from every other behaviour
    near_fraction: float = config_field(0.0, check=_fraction)
    behaviour_names: list[str] = field(default_factory=lambda: ["bottom", "middle", "top"])
    # share of training trajectories that also meet, as a sentence ranked below their own, an
    # instruction their scene could have had instead (the suite's scene_alternatives: tabletop,
    # another cup or bowl of the same scene, or the other amount). Pairs from two scenes can be told
    # apart by what each scene holds; these only by what the robot did in it
    scene_negatives: float = config_field(0.0, check=_fraction)
    # --- image channels (a video feature): every `image_every`-th frame, downscaled to
    # `image_size` (h, w), through a small CNN to `image_features` values per frame
    # tabletop: 0.4 s between images at 20 Hz; 4 (one per motion token) doubled the CNN's share of
    # a training step
    image_every: int = config_field(8, minimum=1)
    image_size: list[int] = field(default_factory=lambda: [72, 128])  # half the overview's 144x256
    image_features: int = config_field(32, minimum=1)
    # how the CNN's last feature map becomes a frame's features: "grid" (flattened, then linear:
    # keeps where things are) or "max" (the strongest response of each channel anywhere: what is
    # in the image wherever it is)
    image_pooling: str = config_field("grid", check=one_of(IMAGE_POOLING))
    # each image also as its difference from the trajectory's first image: what moved since the
    # start (the picked cup, the poured balls) stands out from what stayed (6 planes into the CNN)
    image_motion: bool = False
    max_length: int = config_field(200, minimum=2)  # frames per trajectory (mountaincar's step limit)
    # class ids 1..object_classes of a "c:" item's objects annotation (tabletop: 23); a box per class
    object_classes: int = config_field(0, minimum=0)
    # a channel that is one "c:" item alone: one token per object class (a learned embedding of the
    # class plus its box's first, last, lowest and highest values over the trajectory) instead of one
    # per time window, so that a word can attend to the object it names
    object_tokens: bool = False
    # ... each token also with how far its object moved and how near it came to the object that moved
    # most (a pour's bowl is the one the cup went to: a relation between two tokens made one's own)
    object_relations: bool = False
    # --- language: WordPiece tokens of the MiniLM wheel's tokenizer.json (no padding), then either
    # the frozen MiniLM encoder's token states ("minilm": meaning shared across synonyms) or a
    # trainable embedding of the token ids ("learned": the research's BERT-tokens-only input)
    language_encoder: str = config_field("minilm", check=one_of(LANGUAGE_ENCODERS))
    max_tokens: int = config_field(32, minimum=2)  # longer sentences are cut (with a warning-free [SEP])
    learned_embedding_size: int = config_field(32, minimum=1)
    # --- model (the research's routed cross-modal transformer)
    model_size: int = config_field(32, minimum=1)  # d_m: every channel's width after its Conv1D
    heads: int = config_field(4, minimum=1)
    kernel_size: int = config_field(4, minimum=1)  # of the per-channel Conv1D (at least `stride`)
    # steps per trajectory token: 4 turns mountaincar's 200 steps (20 Hz) into 50 tokens (5 Hz); the
    # attention over 200 was 2.7 s per batch of 32 pairs on this CPU
    stride: int = config_field(4, minimum=1)
    feedforward_factor: int = config_field(2, minimum=1)  # hidden width of each block's GELU FFN
    mlp_hidden: int = config_field(64, minimum=1)  # the two-layer reward head
    dropout: float = config_field(0.1, minimum=0, check=lambda v: None if v < 1 else "must be below 1")
    # --- loss: "contrastive" is eq. 6.3 (pairs of different behaviours: for each sentence, its own
    # trajectory above the other); "symmetric" adds, for each trajectory, its own sentence above the
    # other one, so that scores compare across sentences (Mountain Car, against eq. 6.3 alone, mean
    # of three training seeds: success detection on BC rollouts of tuning seeds AUROC 0.971
    # against 0.937, validation episodes with the novel `tune` sentences 0.846 against 0.789;
    # validation separation 6.5 against 8.5 std, both far past 3); for the ablation, MSE to +1 / -1
    loss: str = config_field("symmetric", check=one_of(LOSSES))
    # --- optimisation (the research: Adam 1e-5 "until convergence"; chosen here on validation)
    steps: int = 800  # validation loss flat from step 400 on (a 200-episode collection); best kept
    batch_size: int = 32
    lr: float = 3e-4
    eval_every: int = 100
    split: list[float] = field(default_factory=lambda: [0.7, 0.15, 0.15])

    def __post_init__(self) -> None:
        super().__post_init__()
        self.input_features = sorted(
            {CHANNEL_ITEM.match(i)["key"] for items in self.channel_items().values() for i in items}
        )
        self.output_features = [] if self.episode_fields() else [self.behaviour_key]
        if len(self.image_size) != 2 or min(self.image_size) < 8:
            raise ConfigError(f"image_size is [height, width] of at least 8 pixels, got {self.image_size}")
        if self.model_size % self.heads:
            raise ConfigError(f"model_size {self.model_size} must be a multiple of heads {self.heads}")
        check_routing(self.channel_routing(), self.channel_names())
        items = [i for its in self.channel_items().values() for i in its]
        if any(CHANNEL_ITEM.match(i)["by_class"] for i in items) and not self.object_classes:
            raise ConfigError(
                "a 'c:' channel item lays boxes out by class: set object_classes (tabletop: 23)"
            )

    def episode_fields(self) -> list[str]:
        """The episode-record fields the behaviour is made of, or [] for a per-frame feature."""
        return episode_fields(self.behaviour_key)

    def channel_items(self) -> dict[str, list[str]]:
        return parse_channels(self.channels)

    def channel_names(self) -> list[str]:
        return [LANGUAGE, *self.channel_items()]

    def channel_routing(self) -> list[list[int]]:
        """`routing`, or the default when it is empty (computed, not stored: a run's config.json keeps
        `[]`, so `--set channels=...` gets the default routing of its own channels)."""
        if self.routing:
            return self.routing
        n = len(self.channels) + 1
        return [[0] + [1] * (n - 1)] + [[1] + [0] * (n - 1) for _ in range(n - 1)]

    def windows(self) -> dict[str, list[int]]:
        """Current frames only: `select_samples` reads whole episodes from the table itself."""
        keys = [*self.input_features, *self.output_features] + ([self.prefix_key] if self.prefix_key else [])
        return {key: [0] for key in dict.fromkeys(keys)}


def check_routing(routing: list[list[int]], names: list[str]) -> None:
    """A square 0/1 matrix over the channels in which every channel attends to at least one other."""
    n = len(names)
    if len(routing) != n or any(len(row) != n for row in routing):
        shape = f"{len(routing)}x{len(routing[0]) if routing else 0}"
        raise ConfigError(f"routing must be {n}x{n} over the channels {names}, got {shape}")
    if any(v not in (0, 1) for row in routing for v in row):
        raise ConfigError(f"routing holds only 0 and 1, got {routing}")
    silent = [names[i] for i, row in enumerate(routing) if not any(row)]
    if silent:
        raise ConfigError(f"routing: channel(s) {silent} attend to nothing (a row of zeros)")
