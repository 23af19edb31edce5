"""Descriptions, traces and image regions in and out of the captioner: the vocabulary, word ids,
the detector's regions of an episode's first and last frames, and the per-episode samples."""

from __future__ import annotations

import hashlib
import re
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from mmhub.errors import CheckpointError, DatasetError

from .configuration_captioner import (
    END,
    IMAGE,
    JOINTS,
    OBJECTS,
    PAD,
    SPECIAL_WORDS,
    START,
    UNKNOWN,
    CaptionerConfig,
)

_WORD = re.compile(r"[a-z0-9']+")


# --- words ---------------------------------------------------------------------------------------
def sentence_words(text: str) -> list[str]:
    """A description as lower-case words (punctuation dropped: the parser ignores it too)."""
    return _WORD.findall(text.lower())


def build_vocabulary(sentences: list[str], known: list[str] = ()) -> list[str]:
    """The special tokens, then every word of `known` (a vocabulary) and `sentences`, sorted."""
    words = {w for s in sentences for w in sentence_words(s)} | set(known)
    return [*SPECIAL_WORDS, *sorted(words - set(SPECIAL_WORDS))]


def vocabulary_digest(vocabulary: list[str]) -> torch.Tensor:
    """The vocabulary's SHA-256 as 32 bytes, kept with the weights: a config whose words differ from
    the ones the model was trained on is refused at load, not decoded into the wrong words."""
    digest = hashlib.sha256("\n".join(vocabulary).encode()).digest()
    return torch.tensor(list(digest), dtype=torch.uint8)


class Vocabulary:
    def __init__(self, words: list[str]) -> None:
        if list(words[: len(SPECIAL_WORDS)]) != list(SPECIAL_WORDS):
            raise CheckpointError(
                f"captioner vocabulary must start with {list(SPECIAL_WORDS)}, got {list(words[:4])}; "
                "train a new run (its vocabulary: the describe suite's words and the training descriptions')"
            )
        self.words = list(words)
        self.index = {w: i for i, w in enumerate(self.words)}
        self.pad, self.start, self.end, self.unknown = (self.index[w] for w in (PAD, START, END, UNKNOWN))

    def __len__(self) -> int:
        return len(self.words)

    def encode(self, text: str, max_words: int) -> list[int]:
        """<soc> word ids <eos>, cut to `max_words` words."""
        ids = [self.index.get(w, self.unknown) for w in sentence_words(text)][:max_words]
        return [self.start, *ids, self.end]

    def decode(self, ids) -> str:
        """Word ids up to the first <eos> as a sentence (specials dropped)."""
        words = []
        for i in ids:
            if int(i) == self.end:
                break
            if int(i) not in (self.pad, self.start):
                words.append(self.words[int(i)])
        return " ".join(words)


# --- image regions -------------------------------------------------------------------------------
# A region is [feature..., box (4), score, class indicator (num_classes) x score, mean colour (3),
# with `hue` also its hue (cos, sin)]: the detector's stride-4 feature and its score, or for a
# recorded box no feature and score 1. The mean colour inside the box is added because the detector
# learns classes, which colour does not tell apart (it is trained under colour jitter), while the
# descriptions name colours. The six colours differ in the mean by 0.15-0.3 in one channel (the
# table around the object dilutes them), in hue by 20-100 degrees: as a unit vector the hue is as
# large an input as the class indicator.
def region_width(num_classes: int, feature_dim: int = 0, paired: bool = False, hue: bool = False) -> int:
    return (feature_dim + 4 + 1 + num_classes + 3 + (2 if hue else 0)) * (2 if paired else 1)


def class_columns(num_classes: int, feature_dim: int = 0) -> slice:
    """Where a region's class indicator lies (of a paired region: the first image's)."""
    return slice(feature_dim + 5, feature_dim + 5 + num_classes)


def region_vectors(
    images, boxes, scores, classes, num_classes, features=None, hue=False, white_balance=False
) -> torch.Tensor:
    """(B, k, width) from (B, 3, H, W) images in [0, 1], (B, k, 4) boxes, (B, k) scores and class
    ids (1..num_classes; 0: an empty slot, all zeros), optional (B, k, f) features; `white_balance`:
    the colours as seen under the light that makes the table its own colour (`balanced`)."""
    present = (classes > 0).float().unsqueeze(-1)
    indicator = F.one_hot((classes - 1).clamp_min(0).long(), num_classes).float() * present
    score = scores.float().unsqueeze(-1)
    colour = box_colours(images, boxes.float())
    if white_balance:
        colour = balanced(colour, table_light(images, boxes.float(), classes > 0))
    parts = [boxes.float(), score, indicator * score, colour, *([hue_vector(colour)] if hue else [])]
    if features is not None:
        parts.insert(0, features)
    return torch.cat(parts, -1) * present


# The table's albedo (envs/common/world.py's TABLE_COLOUR): what its pixels show under a white light
TABLE_ALBEDO = (0.72, 0.66, 0.56)
DARK = 0.1  # pixels no brighter than this in any channel: the unlit background, shadows


def table_light(images: torch.Tensor, boxes: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
    """(B, 3) the light's colour as the table shows it: the mean of the commonest colour (16 levels
    a channel) among each image's pixels outside every present box that are not dark. The table is
    one flat surface, evenly lit, so its pixels share one colour; the arms' curved surfaces spread
    over many, and the dark background (not lit at all) is left out."""
    covered = (box_masks(images.shape[-2:], boxes) * present.float()[..., None, None]).amax(1) > 0
    lights = []
    for image, hidden in zip(images, covered, strict=True):
        pixels = image.flatten(1)[:, ~hidden.flatten()].T  # (N, 3)
        pixels = pixels[pixels.amax(1) > DARK]
        if not len(pixels):
            pixels = image.flatten(1).T
        bins = (pixels * 15.999).long() @ torch.tensor([256, 16, 1])
        values, counts = bins.unique(return_counts=True)
        lights.append(pixels[bins == values[counts.argmax()]].mean(0))
    return torch.stack(lights)


def balanced(colours: torch.Tensor, light: torch.Tensor) -> torch.Tensor:
    """(B, k, 3) colours seen under (B, 3) `light` as the table's white light would show them (von
    Kries: each channel scaled by the table's albedo over what the table shows), clipped to [0, 1].
    A coloured light shifts every hue; the ratio to the table undoes the shift."""
    gain = torch.tensor(TABLE_ALBEDO, dtype=colours.dtype) / light.clamp_min(1e-3)
    return (colours * gain[:, None, :]).clamp(0, 1)


def hue_vector(rgb: torch.Tensor) -> torch.Tensor:
    """(..., 2) the hue of (..., 3) colours as a unit vector: the direction of the colour in the
    chroma plane (R - (G + B) / 2, sqrt(3) / 2 (G - B)); (0, 0) for a grey."""
    r, g, b = rgb.unbind(-1)
    chroma = torch.stack([r - (g + b) / 2, (3**0.5 / 2) * (g - b)], -1)
    return chroma / chroma.norm(dim=-1, keepdim=True).clamp_min(1e-3)


def detected_regions(
    detector, images: torch.Tensor, regions: int, hue: bool = False, white_balance: bool = False
) -> torch.Tensor:
    """The detector's `regions` most confident detections of each image."""
    found = detector.detect(images, top_k=regions)
    c = detector.config
    return region_vectors(
        images,
        found["boxes"],
        found["scores"],
        found["classes"],
        c.num_classes,
        found["features"],
        hue,
        white_balance,
    )


def recorded_regions(
    images: torch.Tensor,
    labels: torch.Tensor,
    num_classes: int,
    paired: bool = False,
    hue: bool = False,
    white_balance: bool = False,
) -> torch.Tensor:
    """The recorded objects of B images from their (B, slots * 5) `annotation.objects`: (B, slots,
    width), each image's regions left to right; or with `paired`, of an episode's first and last
    image (B = 2), (1, slots, 2 * width): each object's region in the first image beside its region
    in the last, left to right as they stood at the start. Left to right, not in slot order: the
    suite records the acted object in slot 0, an order that would tell the captioner which object
    was acted on without looking."""
    labels = labels.float().reshape(labels.shape[0], -1, 5)
    classes = labels[..., 0].round().long()
    regions = region_vectors(
        images,
        labels[..., 1:],
        (classes > 0).float(),
        classes,
        num_classes,
        hue=hue,
        white_balance=white_balance,
    )
    centre_x = torch.where(classes > 0, (labels[..., 2] + labels[..., 4]) / 2, torch.inf)
    if paired:
        if labels.shape[0] != 2:
            raise ValueError(f"paired regions: an episode's first and last image, got {labels.shape[0]}")
        regions, centre_x = torch.cat([regions[0], regions[1]], -1)[None], centre_x[:1]
    order = torch.sort(centre_x, dim=1, stable=True).indices
    return regions.gather(1, order.unsqueeze(-1).expand_as(regions))


def box_masks(size: tuple[int, int], boxes: torch.Tensor) -> torch.Tensor:
    """(B, k, H, W) 1 inside each normalized (ymin, xmin, ymax, xmax) box of a (H, W) image."""
    h, w = size
    ys = (torch.arange(h) + 0.5) / h
    xs = (torch.arange(w) + 0.5) / w
    inside_y = (ys >= boxes[..., 0:1]) & (ys <= boxes[..., 2:3])  # (B, k, H)
    inside_x = (xs >= boxes[..., 1:2]) & (xs <= boxes[..., 3:4])  # (B, k, W)
    return inside_y.unsqueeze(-1).float() * inside_x.unsqueeze(-2).float()


def box_colours(images: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """(B, k, 3) mean colour of each normalized (ymin, xmin, ymax, xmax) box of (B, 3, H, W) images."""
    mask = box_masks(images.shape[-2:], boxes)
    total = torch.einsum("bkhw,bchw->bkc", mask, images)
    return total / mask.sum((-2, -1)).clamp_min(1).unsqueeze(-1)


def episode_regions(policy, table, episodes: list[int], split: str) -> torch.Tensor:
    """(N, 2 * k, width): the regions of each episode's first, then last overview image."""
    from tqdm import tqdm

    found = []
    for episode in tqdm(episodes, desc=f"regions of first and last frames ({split})", unit="ep", leave=False):
        images = table.episode_images(IMAGE, episode, [0, -1])
        labels = None
        if not policy.config.detected:
            frames = table.episode_frames(episode)
            labels = table.columns[OBJECTS][[frames.start, frames.stop - 1]]
        found.append(policy.image_regions(images, labels).reshape(-1, policy.region_size))
    return torch.stack(found) if found else torch.zeros(0, 1, policy.region_size)


# --- samples -------------------------------------------------------------------------------------
def episode_trace(joints: torch.Tensor, config: CaptionerConfig) -> torch.Tensor:
    """Every `trace_stride`-th frame of one episode's (T, 14) trace, the last frame always kept."""
    if joints.shape[0] > config.max_frames:
        raise ValueError(
            f"the joint trace has {joints.shape[0]} frames, more than max_frames={config.max_frames}"
        )
    keep = list(range(0, joints.shape[0], config.trace_stride))
    if keep[-1] != joints.shape[0] - 1:
        keep.append(joints.shape[0] - 1)
    return joints[keep].float()


def pad_stack(sequences: list[torch.Tensor], value: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, T_max, ...) padded with `value`, and the (N,) lengths."""
    lengths = torch.tensor([len(s) for s in sequences], dtype=torch.long)
    longest = int(lengths.max()) if len(sequences) else 1
    out = torch.full((len(sequences), longest, *sequences[0].shape[1:]) if sequences else (0, 1), value)
    for i, s in enumerate(sequences):
        out[i, : len(s)] = s
    return out, lengths


class CaptionSamples(Dataset):
    """One sample per episode: its trace, its images' regions (when read) and its description's
    word ids; `truth` keeps each episode's description for the parser's metrics."""

    def __init__(
        self, table, episodes: list[int], tensors: dict[str, torch.Tensor], truth: list[str]
    ) -> None:
        self.table, self.episodes, self.tensors, self.truth = table, episodes, tensors, truth

    def __len__(self) -> int:
        return len(self.episodes)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return {k: v[0] for k, v in self.get_batch(torch.as_tensor([i])).items()}

    def get_batch(self, rows: torch.Tensor) -> dict[str, Any]:
        drawn = ("paraphrases", "paraphrase_lengths")  # a batch carries only the drawn sentence
        batch = {"index": rows, **{k: v[rows] for k, v in self.tensors.items() if k not in drawn}}
        if "paraphrases" in self.tensors:  # a training batch: one of each episode's sentences at random
            words, lengths = self.tensors["paraphrases"][rows], self.tensors["paraphrase_lengths"][rows]
            pick = torch.randint(words.shape[1], (len(rows),))
            batch["words"], batch["word_length"] = (
                words[torch.arange(len(rows)), pick],
                lengths.gather(1, pick[:, None])[:, 0],
            )
        return batch


def caption_samples(policy, dataset, split: str) -> CaptionSamples:
    """The samples of a `WindowedDataset`'s episodes for `policy` (a captioner)."""
    table, config = dataset.table, policy.config
    if table.suite != "describe":
        raise DatasetError(
            f"the captioner describes describe-suite episodes (its objects, its parser); {table.root} is a "
            f"{table.suite!r} dataset (record one with `mmhub collect describe`)"
        )
    if JOINTS not in table.features or list(table.features[JOINTS]["shape"]) != [14]:
        have = table.features.get(JOINTS, {}).get("shape")
        raise DatasetError(
            f"the captioner reads {JOINTS} as both arms' 14 joints and grippers; {table.root} has "
            f"{'no ' + JOINTS if have is None else f'shape {have}'} (record it with `mmhub collect describe`)"
        )
    episodes = list(dataset.episodes)
    truth = [table.task(int(table.bounds.start[e])) for e in episodes]
    traces = []
    for e in episodes:
        try:
            traces.append(policy.normalized_trace(episode_trace(table.episode_values(JOINTS, e), config)))
        except ValueError as error:
            raise DatasetError(
                f"{table.root}, episode {e}: {error}; train with a larger max_frames"
            ) from error
    trace, trace_length = pad_stack(traces)
    words, word_length = pad_stack(
        [torch.tensor(policy.vocabulary.encode(t, config.max_words), dtype=torch.long) for t in truth],
        policy.vocabulary.pad,
    )
    tensors = {
        "trace": trace,
        "trace_length": trace_length,
        "words": words.long(),
        "word_length": word_length,
    }
    if split == "train" and config.paraphrases:
        tensors["paraphrases"], tensors["paraphrase_lengths"] = paraphrase_words(policy, truth)
    if config.reads_images:
        tensors["regions"] = episode_regions(policy, table, episodes, split)
    return CaptionSamples(table, episodes, tensors, truth)


def paraphrase_words(policy, truth: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, 1 + paraphrases, L) word ids and (N, 1 + paraphrases) lengths: each description, then
    `paraphrases` more sentences the suite's templates say of the same features (random templates
    and synonyms, seeded by the run's seed)."""
    from mmhub.envs.describe.language import describe, parse

    config, rng = policy.config, np.random.default_rng(policy.config.seed)
    sentences = []
    for text in truth:
        said = parse(text)
        if said is None:
            raise DatasetError(f"the description {text!r} is not one the describe templates say")
        more = [describe(said.task, said.features, rng).text for _ in range(config.paraphrases)]
        sentences += [text, *more]
    ids = [torch.tensor(policy.vocabulary.encode(s, config.max_words), dtype=torch.long) for s in sentences]
    words, lengths = pad_stack(ids, policy.vocabulary.pad)
    return words.long().reshape(len(truth), -1, words.shape[1]), lengths.reshape(len(truth), -1)
