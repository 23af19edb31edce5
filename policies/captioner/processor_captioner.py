"""Descriptions, traces and image regions in and out of the captioner: the vocabulary, word ids,
the detector's regions of an episode's first and last frames, and the per-episode samples."""

from __future__ import annotations

import hashlib
import re
from typing import Any

import torch
from torch.utils.data import Dataset

from mmhub.errors import CheckpointError, DatasetError

from .configuration_captioner import END, IMAGE, JOINTS, PAD, SPECIAL_WORDS, START, UNKNOWN, CaptionerConfig

_WORD = re.compile(r"[a-z0-9']+")


# --- words ---------------------------------------------------------------------------------------
def sentence_words(text: str) -> list[str]:
    """A description as lower-case words (punctuation dropped: the parser ignores it too)."""
    return _WORD.findall(text.lower())


def build_vocabulary(sentences: list[str]) -> list[str]:
    """The special tokens, then every word of `sentences` in sorted order."""
    words = sorted({w for s in sentences for w in sentence_words(s)})
    return [*SPECIAL_WORDS, *words]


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
                "train a new run (the vocabulary is built from the training descriptions)"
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
def region_width(detector_config) -> int:
    """Region feature, box, score, class indicator and mean colour inside the box."""
    return detector_config.feature_dim + 4 + 1 + detector_config.num_classes + 3


def image_regions(detector, images: torch.Tensor, regions: int) -> torch.Tensor:
    """(B, regions, region_width) for (B, 3, H, W) images in [0, 1]: per detection its stride-4
    feature, box, score and class (one-hot, scaled by the score), and the mean colour inside the
    box. The colour is added because the detector learns classes, which colour does not tell apart
    (it is trained under colour jitter), while the descriptions name colours."""
    found = detector.detect(images, top_k=regions)
    classes = torch.nn.functional.one_hot(found["classes"] - 1, detector.config.num_classes).float()
    colours = box_colours(images, found["boxes"])
    score = found["scores"].unsqueeze(-1)
    return torch.cat([found["features"], found["boxes"], score, classes * score, colours], -1)


def box_colours(images: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """(B, k, 3) mean colour of each normalized (ymin, xmin, ymax, xmax) box of (B, 3, H, W) images."""
    batch, _, h, w = images.shape
    ys = (torch.arange(h) + 0.5) / h
    xs = (torch.arange(w) + 0.5) / w
    inside_y = (ys >= boxes[..., 0:1]) & (ys <= boxes[..., 2:3])  # (B, k, H)
    inside_x = (xs >= boxes[..., 1:2]) & (xs <= boxes[..., 3:4])  # (B, k, W)
    mask = inside_y.unsqueeze(-1).float() * inside_x.unsqueeze(-2).float()  # (B, k, H, W)
    total = torch.einsum("bkhw,bchw->bkc", mask, images)
    return total / mask.sum((-2, -1)).clamp_min(1).unsqueeze(-1)


def episode_regions(detector, table, episodes: list[int], regions: int, split: str) -> torch.Tensor:
    """(N, 2 * regions, width): the regions of each episode's first, then last overview image."""
    from mmhub.policies.detector.processor_detector import image_batch
    from tqdm import tqdm

    found = []
    for episode in tqdm(episodes, desc=f"detect first and last frames ({split})", unit="ep", leave=False):
        images = image_batch(table.episode_images(IMAGE, episode, [0, -1]), detector.image_hw)
        found.append(image_regions(detector, images, regions).reshape(2 * regions, -1))
    return torch.stack(found) if found else torch.zeros(0, 2 * regions, region_width(detector.config))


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
        return {"index": rows, **{k: v[rows] for k, v in self.tensors.items()}}


def caption_samples(policy, dataset, split: str) -> CaptionSamples:
    """The samples of a `WindowedDataset`'s episodes for `policy` (a captioner)."""
    table, config = dataset.table, policy.config
    if JOINTS not in table.features or table.features[JOINTS]["shape"] != [14]:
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
    if config.reads_images:
        tensors["regions"] = episode_regions(policy.detector, table, episodes, config.regions, split)
    return CaptionSamples(table, episodes, tensors, truth)
