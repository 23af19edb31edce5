"""The captioner (research section 5.3): a description of what the robots did, from the detected
regions of the pre- and post-action images and the 14-d joint trace of both robots.

The research's model (`AttentionGRU`): I^e = relu(I^r W + b) for the 2 x 25 regions; J^e, h =
GRU(relu(J W + b)) for the trace (eq. 5.2). At every word, the decoder's state h attends over J^e
and over I^e (C^J = softmax(f_C(h, J^e)) J^e, C^I likewise), one self-attention over [C^J, C^I]
gives the context (eq. 5.3, f_C(Q, X) = tanh(Q W^q + b^q + X W^x + b^x) W + b with 70% dropout),
and a GRU over [embedding(word), context] gives the next state and the word's logits (eq. 5.4).
The baseline (`TransformerCaptioner`) is torch.nn.Transformer over the same regions and trace.

Both expose `encode(batch) -> memory`, `start(memory) -> state`, `step(memory, state, words) ->
(logits, state)` and `teacher_forced(batch, memory) -> logits`, so one greedy decoder, one beam
search and one Monte Carlo predictor serve both.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from mmhub.envs.describe.language import OBJECTS as DESCRIBE_OBJECTS
from torch import nn

from mmhub.errors import CheckpointError
from mmhub.normalize import Normalizer
from mmhub.policy import Policy, Prediction, load_config

from .configuration_captioner import IMAGE, JOINTS, OBJECTS, SPECIAL_WORDS, CaptionerConfig
from .processor_captioner import (
    Vocabulary,
    build_vocabulary,
    caption_samples,
    class_columns,
    detected_regions,
    episode_trace,
    recorded_regions,
    region_width,
    vocabulary_digest,
)

DOFS = 14  # both arms' 6 joints and grippers
Memory = dict[str, torch.Tensor]


def masked_softmax(scores: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return torch.softmax(scores.masked_fill(~mask, float("-inf")), -1)


def lengths_mask(lengths: torch.Tensor, size: int) -> torch.Tensor:
    return torch.arange(size, device=lengths.device)[None] < lengths[:, None]


class AdditiveAttention(nn.Module):
    """f_C(Q, X) = tanh(Q W^q + b^q + X W^x + b^x) W + b (eq. 5.3) as softmax weights of every
    query over the (masked) elements. The dropout falls on the two projections: on the pairwise
    tanh it would cost a (queries x elements x size) mask per word."""

    def __init__(self, query_size: int, value_size: int, size: int, dropout: float) -> None:
        super().__init__()
        self.query, self.value = nn.Linear(query_size, size), nn.Linear(value_size, size)
        self.score = nn.Linear(size, 1)
        self.dropout = nn.Dropout(dropout)

    def forward(self, queries: torch.Tensor, values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(B, Q, dq), (B, X, dx), (B, X) bool -> (B, Q, X) weights."""
        q = self.dropout(self.query(queries)).unsqueeze(2)
        x = self.dropout(self.value(values)).unsqueeze(1)
        scores = self.score(torch.tanh(q + x)).squeeze(-1)
        return masked_softmax(scores, mask[:, None, :])


class AttentionGRU(nn.Module):
    """The research's captioner (eqs. 5.2-5.4)."""

    def __init__(
        self, config: CaptionerConfig, words: int, region_size: int, region_classes: slice | None = None
    ) -> None:
        super().__init__()
        c, hidden = config, config.hidden_size
        self.reads_images, self.reads_joints = c.reads_images, c.reads_joints
        # class words: each word's logit also gets a learned term of the class the region attention
        # rests on, the same for every task (a glass learnt in picks is a glass in an exchange)
        self.region_classes = region_classes if c.reads_images and c.class_words else None
        if self.region_classes is not None:
            span = self.region_classes
            self.class_words = nn.Linear(span.stop - span.start, words, bias=False)
        if self.reads_joints:
            self.joint_in = nn.Linear(DOFS, hidden)
            self.motion = nn.GRU(hidden, hidden, batch_first=True)
            self.attend_joints = AdditiveAttention(hidden, hidden, c.attention_size, c.attention_dropout)
        if self.reads_images:
            self.region_in = nn.Linear(region_size, hidden)
            self.attend_regions = AdditiveAttention(hidden, hidden, c.attention_size, c.attention_dropout)
            if not self.reads_joints:  # no motion state to start from: the regions' mean gives it
                self.image_state = nn.Linear(hidden, hidden)
        self.attend_context = AdditiveAttention(hidden, hidden, c.attention_size, c.attention_dropout)
        self.embedding = nn.Embedding(words, c.embedding_size)
        self.decoder = nn.GRUCell(c.embedding_size + hidden, hidden)
        self.out = nn.Linear(hidden, words)

    def encode(self, batch: dict[str, Any]) -> Memory:
        memory: Memory = {}
        if self.reads_joints:
            trace = batch["trace"]
            mask = lengths_mask(batch["trace_length"], trace.shape[1])
            packed = nn.utils.rnn.pack_padded_sequence(
                F.relu(self.joint_in(trace)),
                batch["trace_length"].cpu(),
                batch_first=True,
                enforce_sorted=False,
            )
            states, last = self.motion(packed)
            memory["joints"] = nn.utils.rnn.pad_packed_sequence(
                states, batch_first=True, total_length=trace.shape[1]
            )[0]
            memory["joints_mask"], memory["state"] = mask, last[0]
        if self.reads_images:
            regions = F.relu(self.region_in(batch["regions"]))
            memory["regions"] = regions
            if self.region_classes is not None:
                memory["classes"] = batch["regions"][..., self.region_classes]
            memory["regions_mask"] = torch.ones(regions.shape[:2], dtype=torch.bool, device=regions.device)
            if not self.reads_joints:
                memory["state"] = torch.tanh(self.image_state(regions.mean(1)))
        return memory

    def start(self, memory: Memory) -> Memory:
        return {"h": memory["state"]}

    def context(self, memory: Memory, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The context of the decoder's state h: cross-attention over J^e and I^e (each element
        weighted, not summed), self-attention over both, summed over the elements; and the region
        attention's (B, 1, regions) weights (None without images)."""
        parts, masks, region_weights = [], [], None
        query = h.unsqueeze(1)
        if self.reads_joints:
            weights = self.attend_joints(query, memory["joints"], memory["joints_mask"])
            parts.append(weights.transpose(1, 2) * memory["joints"])
            masks.append(memory["joints_mask"])
        if self.reads_images:
            region_weights = self.attend_regions(query, memory["regions"], memory["regions_mask"])
            parts.append(region_weights.transpose(1, 2) * memory["regions"])
            masks.append(memory["regions_mask"])
        elements, mask = torch.cat(parts, 1), torch.cat(masks, 1)
        attended = self.attend_context(elements, elements, mask) @ elements
        return (attended * mask.unsqueeze(-1)).sum(1), region_weights

    def step(self, memory: Memory, state: Memory, words: torch.Tensor) -> tuple[torch.Tensor, Memory]:
        h = state["h"]
        context, region_weights = self.context(memory, h)
        h = self.decoder(torch.cat([self.embedding(words), context], -1), h)
        logits = self.out(h)
        if self.region_classes is not None:
            logits = logits + self.class_words((region_weights @ memory["classes"])[:, 0])
        return logits, {"h": h}

    def teacher_forced(self, batch: dict[str, Any], memory: Memory) -> torch.Tensor:
        """(B, L - 1, words) logits of each next word given the true ones before it."""
        words, state, logits = batch["words"], self.start(memory), []
        longest = int(batch["word_length"].max())
        for t in range(longest - 1):
            step_logits, state = self.step(memory, state, words[:, t])
            logits.append(step_logits)
        return torch.stack(logits, 1)


class TransformerCaptioner(nn.Module):
    """The baseline: a standard encoder-decoder transformer over the concatenated regions (with an
    embedding of which image each is from) and trace steps (with learned positions)."""

    def __init__(
        self, config: CaptionerConfig, words: int, region_size: int, region_classes: slice | None = None
    ) -> None:
        super().__init__()
        c, d = config, config.hidden_size
        self.reads_images, self.reads_joints = c.reads_images, c.reads_joints
        if self.reads_joints:
            self.joint_in = nn.Linear(DOFS, d)
            self.trace_position = nn.Embedding(-(-c.max_frames // c.trace_stride) + 1, d)
        if self.reads_images:
            self.region_in = nn.Linear(region_size, d)
            self.paired = c.paired  # a paired element holds both images
            if not self.paired:
                self.image_index = nn.Embedding(2, d)  # before / after the action
        self.embedding = nn.Embedding(words, d)
        self.word_position = nn.Embedding(c.max_words + 2, d)
        layer = nn.TransformerEncoderLayer(
            d, c.transformer_heads, 2 * d, c.transformer_dropout, batch_first=True
        )
        # no nested tensors: their fast path is a prototype and warns on every padded batch
        encoder = nn.TransformerEncoder(layer, c.transformer_layers, enable_nested_tensor=False)
        self.transformer = nn.Transformer(
            d,
            c.transformer_heads,
            num_decoder_layers=c.transformer_layers,
            dim_feedforward=2 * d,
            dropout=c.transformer_dropout,
            custom_encoder=encoder,
            batch_first=True,
        )
        self.out = nn.Linear(d, words)

    def encode(self, batch: dict[str, Any]) -> Memory:
        tokens, masks = [], []
        if self.reads_joints:
            trace = batch["trace"]
            positions = torch.arange(trace.shape[1], device=trace.device)
            tokens.append(self.joint_in(trace) + self.trace_position(positions))
            masks.append(lengths_mask(batch["trace_length"], trace.shape[1]))
        if self.reads_images:
            regions = batch["regions"]
            tokens.append(self.region_in(regions))
            if not self.paired:
                half = regions.shape[1] // 2
                which = (torch.arange(regions.shape[1], device=regions.device) >= half).long()
                tokens[-1] = tokens[-1] + self.image_index(which)
            masks.append(torch.ones(regions.shape[:2], dtype=torch.bool, device=regions.device))
        source, mask = torch.cat(tokens, 1), torch.cat(masks, 1)
        return {"encoded": self.transformer.encoder(source, src_key_padding_mask=~mask), "mask": mask}

    def start(self, memory: Memory) -> Memory:
        batch = memory["encoded"].shape[0]
        return {"prefix": torch.zeros(batch, 0, dtype=torch.long, device=memory["encoded"].device)}

    def _decode(self, memory: Memory, words: torch.Tensor) -> torch.Tensor:
        positions = torch.arange(words.shape[1], device=words.device)
        target = self.embedding(words) + self.word_position(positions)
        causal = nn.Transformer.generate_square_subsequent_mask(words.shape[1], device=words.device)
        hidden = self.transformer.decoder(
            target,
            memory["encoded"],
            tgt_mask=causal,
            tgt_is_causal=True,
            memory_key_padding_mask=~memory["mask"],
        )
        return self.out(hidden)

    def step(self, memory: Memory, state: Memory, words: torch.Tensor) -> tuple[torch.Tensor, Memory]:
        prefix = torch.cat([state["prefix"], words[:, None]], 1)
        return self._decode(memory, prefix)[:, -1], {"prefix": prefix}

    def teacher_forced(self, batch: dict[str, Any], memory: Memory) -> torch.Tensor:
        longest = int(batch["word_length"].max())
        return self._decode(memory, batch["words"][:, : longest - 1])


ARCHITECTURES = {"attention_gru": AttentionGRU, "transformer": TransformerCaptioner}


def reorder(tensors: Memory, order: torch.Tensor) -> Memory:
    return {k: v.index_select(0, order) for k, v in tensors.items()}


def sayable(logits: torch.Tensor, vocabulary: Vocabulary, position: int = 1) -> torch.Tensor:
    """Logits with <pad>, <soc> and <unk> ruled out (no sentence says them), and <eos> at the
    first position (a description says at least one word)."""
    logits = logits.float().clone()
    never = [vocabulary.pad, vocabulary.start, vocabulary.unknown] + (
        [vocabulary.end] if position == 0 else []
    )
    logits[..., never] = float("-inf")
    return logits


def greedy_search(
    model: nn.Module, memory: Memory, vocabulary: Vocabulary, max_words: int
) -> list[list[int]]:
    """Per batch item, the most probable word at every position, up to <eos> (at most `max_words`
    words before it)."""
    batch = next(iter(memory.values())).shape[0]
    state = model.start(memory)
    words = torch.full((batch,), vocabulary.start, dtype=torch.long)
    said, done = [], torch.zeros(batch, dtype=torch.bool)
    for position in range(max_words + 1):
        logits, state = model.step(memory, state, words)
        words = sayable(logits, vocabulary, position).argmax(-1)
        if position == max_words:
            words = torch.full_like(words, vocabulary.end)
        said.append(words)
        done = done | (words == vocabulary.end)
        if bool(done.all()):
            break
    rows = torch.stack(said, 1).tolist()
    return [row[: row.index(vocabulary.end) + 1] for row in rows]


def beam_search(
    model: nn.Module,
    memory: Memory,
    vocabulary: Vocabulary,
    width: int,
    max_words: int,
    length_penalty: float = 0.0,
) -> list[list[tuple[list[int], float]]]:
    """Per batch item, the `width` best sentences the beam finds (word ids ending in <eos>, 1 to
    `max_words` words before it) and their scores, best first. The beam keeps the `width` most
    probable unfinished sentences; every sentence that ends on the way is kept with its score, the
    log-probability divided by ((5 + length) / 6) ** length_penalty (0: the log-probability itself;
    above 0, longer sentences are less penalized for their extra words)."""
    batch = next(iter(memory.values())).shape[0]
    memory = reorder(memory, torch.arange(batch).repeat_interleave(width))
    state = model.start(memory)
    words = torch.full((batch * width,), vocabulary.start, dtype=torch.long)
    scores = torch.full((batch, width), float("-inf"))
    scores[:, 0] = 0.0  # one live beam at the start: the others would repeat it
    history = torch.zeros(batch * width, 0, dtype=torch.long)
    ended: list[list[tuple[float, list[int]]]] = [[] for _ in range(batch)]
    for position in range(max_words + 1):
        logits, state = model.step(memory, state, words)
        total = scores.reshape(-1, 1) + torch.log_softmax(sayable(logits, vocabulary, position), -1)
        for row in torch.nonzero(torch.isfinite(total[:, vocabulary.end])).reshape(-1).tolist():
            ids = [*history[row].tolist(), vocabulary.end]
            score = float(total[row, vocabulary.end]) / ((5 + len(ids)) / 6) ** length_penalty
            ended[row // width].append((score, ids))
        if position == max_words:
            break
        total[:, vocabulary.end] = float("-inf")  # the live beams go on
        scores, index = total.reshape(batch, -1).topk(width, dim=1)
        vocab = total.shape[1]
        order = (torch.arange(batch)[:, None] * width + index // vocab).reshape(-1)
        words = (index % vocab).reshape(-1)
        state, history = reorder(state, order), history[order]
        history = torch.cat([history, words[:, None]], 1)
    return [[(ids, score) for score, ids in sorted(found, key=lambda e: -e[0])[:width]] for found in ended]


class CaptionerPolicy(Policy):
    """A description of an episode: `describe` (beam search) or `predict` (Monte Carlo dropout)."""

    name = "captioner"
    config_class = CaptionerConfig

    def __init__(self, config: CaptionerConfig, stats: dict | None = None) -> None:
        super().__init__(config, stats)
        self.vocabulary = Vocabulary(config.vocabulary)
        self.register_buffer("vocabulary_sha256", vocabulary_digest(config.vocabulary))
        self.normalizer = Normalizer({JOINTS: [DOFS]}, stats)
        if config.detected:
            detector = load_config(config.detector_run)
            classes, features = detector.num_classes, detector.feature_dim
        else:
            classes, features = len(DESCRIBE_OBJECTS), 0
        self.region_size = region_width(classes, features, paired=config.paired, hue=config.hue)
        self.model = ARCHITECTURES[config.architecture](
            config, len(self.vocabulary), self.region_size, class_columns(classes, features)
        )
        self._loaded: dict[str, Policy] = {}
        self._evaluated: tuple[Any, dict[str, Any]] | None = None

    @classmethod
    def complete_config(cls, config: CaptionerConfig, table, train_episodes: list[int]) -> CaptionerConfig:
        """The vocabulary gains every other word of the training episodes' descriptions."""
        sentences = [table.task(int(table.bounds.start[e])) for e in train_episodes]
        config.vocabulary = build_vocabulary(sentences, config.vocabulary[len(SPECIAL_WORDS) :])
        return config

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        saved = state_dict.get("vocabulary_sha256")
        if saved is not None and not torch.equal(saved.to(torch.uint8), self.vocabulary_sha256):
            raise CheckpointError(
                f"the captioner's config.json vocabulary ({len(self.vocabulary)} words) is not the one "
                "its weights were trained with; use the run's own config.json"
            )
        return super().load_state_dict(state_dict, strict=strict, assign=assign)

    @property
    def detector(self) -> Policy:
        if "detector" not in self._loaded:
            from mmhub.policies.detector.modeling_detector import load_detector

            self._loaded["detector"] = load_detector(self.config.detector_run, "describe")
        return self._loaded["detector"]

    def image_regions(self, images: torch.Tensor, labels: torch.Tensor | None = None) -> torch.Tensor:
        """(B, k, region_size) regions of (B, ...) overview images: the detector's, or those of the
        recorded `labels` (B, slots * 5); paired (config.paired), (1, k, region_size) of an
        episode's first and last image."""
        from mmhub.policies.detector.processor_detector import image_batch

        c = self.config
        if c.detected:
            images = image_batch(images, self.detector.image_hw)
            return detected_regions(self.detector, images, c.regions, c.hue, c.white_balance)
        images = image_batch(images, tuple(c.feature_shapes[IMAGE][1:]))
        return recorded_regions(images, labels, len(DESCRIBE_OBJECTS), c.paired, c.hue, c.white_balance)

    def normalized_trace(self, trace: torch.Tensor) -> torch.Tensor:
        if trace.ndim != 2 or trace.shape[1] != DOFS:
            raise ValueError(
                f"the joint trace is (frames, {DOFS}), both arms' joints and grippers; "
                f"got {tuple(trace.shape)}"
            )
        return self.normalizer.normalize(JOINTS, trace.float())

    # --- training ----------------------------------------------------------------------------------
    def select_samples(self, dataset, split: str):
        return caption_samples(self, dataset, split)

    def forward(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        logits = self.model.teacher_forced(batch, self.model.encode(batch))
        target = batch["words"][:, 1 : logits.shape[1] + 1]
        real = target != self.vocabulary.pad
        loss = F.cross_entropy(logits.transpose(1, 2), target, ignore_index=self.vocabulary.pad)
        right = ((logits.argmax(-1) == target) & real).sum() / real.sum().clamp_min(1)
        return {"loss": loss, "word_accuracy": right.detach()}

    # --- describing --------------------------------------------------------------------------------
    def observation_batch(self, observation: dict[str, Any]) -> dict[str, torch.Tensor]:
        """One episode as a batch of one: `observation.joints` (T, 14), the whole trace, and
        `observation.images.overview` (2, ...), the first and the last frame (with recorded boxes,
        also their `annotation.objects`, (2, slots * 5))."""
        batch: dict[str, torch.Tensor] = {}
        if self.config.reads_joints:
            if JOINTS not in observation:
                raise KeyError(
                    f"the captioner reads {JOINTS}, the (T, {DOFS}) joint trace; the observation lacks it"
                )
            joints = torch.as_tensor(np.asarray(observation[JOINTS]), dtype=torch.float32)
            trace = self.normalized_trace(episode_trace(joints, self.config) if joints.ndim == 2 else joints)
            batch["trace"], batch["trace_length"] = trace[None], torch.tensor([len(trace)])
        if self.config.reads_images:
            wanted = [IMAGE] + ([] if self.config.detected else [OBJECTS])
            missing = [k for k in wanted if k not in observation]
            if missing:
                raise KeyError(f"the captioner reads {missing} of the episode's first and last frames")
            values = [torch.as_tensor(np.asarray(observation[k])) for k in wanted]
            if any(v.shape[0] != 2 for v in values):
                counts = [v.shape[0] for v in values]
                raise ValueError(f"{wanted} hold the first and the last frame (2 each), got {counts}")
            labels = None if self.config.detected else values[1]
            batch["regions"] = self.image_regions(values[0], labels).reshape(1, -1, self.region_size)
        return batch

    @torch.no_grad()
    def describe_batch(self, batch: dict[str, Any], beam: bool = True) -> list[str]:
        """A sentence per batch item: the best of the beam search (or greedy decoding)."""
        self.eval()
        memory, c = self.model.encode(batch), self.config
        if not beam:
            return [
                self.vocabulary.decode(ids)
                for ids in greedy_search(self.model, memory, self.vocabulary, c.max_words)
            ]
        beams = beam_search(self.model, memory, self.vocabulary, c.beam_width, c.max_words, c.length_penalty)
        return [self.vocabulary.decode(found[0][0]) for found in beams]

    @torch.no_grad()
    def describe(self, observation: dict[str, Any], beam: bool = True) -> str:
        return self.describe_batch(self.observation_batch(observation), beam)[0]

    @torch.no_grad()
    def predict(self, observation: dict[str, Any], samples: int = 1) -> Prediction:
        """Monte Carlo dropout in one batch of `samples` copies: at each position the copies' word
        distributions, their mean (`mean`, (L, words)) and spread (`std`); the sentence follows the
        mean's most likely word. `extras`: `sentence`, `words`, `word_probability` and `word_std`
        (of each chosen word). With samples=1, dropout is off: greedy decoding. The encoder runs
        once (the research's model has no dropout there); the copies differ in the decoding's."""
        self.eval()
        encoded = self.model.encode(self.observation_batch(observation))
        self.train(samples > 1)
        try:
            memory = {k: v.expand(samples, *v.shape[1:]) for k, v in encoded.items()}
            state = self.model.start(memory)
            word = self.vocabulary.start
            means, stds, chosen = [], [], []
            for position in range(self.config.max_words + 1):
                words = torch.full((samples,), word, dtype=torch.long)
                logits, state = self.model.step(memory, state, words)
                probs = torch.softmax(sayable(logits, self.vocabulary, position), -1)
                mean = probs.mean(0)
                if position == self.config.max_words:
                    mean = F.one_hot(torch.tensor(self.vocabulary.end), mean.shape[0]).float()
                means.append(mean)
                stds.append(probs.std(0) if samples > 1 else torch.zeros_like(mean))
                word = int(mean.argmax())
                chosen.append(word)
                if word == self.vocabulary.end:
                    break
        finally:
            self.eval()
        mean, std = torch.stack(means), torch.stack(stds)
        index = torch.tensor(chosen)
        rows = torch.arange(len(chosen))
        return Prediction(
            mean=mean,
            std=std,
            extras={
                "sentence": self.vocabulary.decode(chosen),
                "words": [self.vocabulary.words[i] for i in chosen],
                "word_probability": mean[rows, index],
                "word_std": std[rows, index],
            },
        )

    # --- offline evaluation ------------------------------------------------------------------------
    def evaluate_offline(self, dataset) -> dict[str, float]:
        return self.caption_metrics(dataset)["summary"]

    def report_offline(self, dataset, report, out) -> None:
        from .evaluation_captioner import report_captions

        report_captions(self.caption_metrics(dataset), dataset, report, self.config)

    def caption_metrics(self, samples) -> dict[str, Any]:
        """`evaluation_captioner.caption_metrics`, once per sample set (`mmhub eval` asks for the
        numbers and then for the report)."""
        from .evaluation_captioner import caption_metrics

        if self._evaluated is None or self._evaluated[0] is not samples:
            self._evaluated = (samples, caption_metrics(self, samples))
        return self._evaluated[1]
