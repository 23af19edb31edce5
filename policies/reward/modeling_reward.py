"""The language-conditioned reward model (research section 6.3.2): per channel a Conv1D, a class
token and positions; routed cross-modal attention between channels; self-attention per channel;
the pooled class tokens through a two-layer MLP give R(trajectory, sentence)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mmhub.errors import DatasetError
from mmhub.policy import Policy, Prediction

from .configuration_reward import LANGUAGE, TASK, RewardConfig
from .processor_reward import (
    BOX,
    ChannelNormalizer,
    PairSamples,
    SentenceFeatures,
    channel_parts,
    pad_sequences,
    read_episodes,
    wordpiece_tokenizer,
)


class ChannelEmbedding(nn.Module):
    """e_i: a Conv1D to d_m whose stride shortens the sequence (attention cost grows with its square),
    a learned class token first, learned positions."""

    def __init__(self, width: int, config: RewardConfig, max_length: int, stride: int) -> None:
        super().__init__()
        self.stride = stride
        kernel = max(config.kernel_size, stride)
        self.pad = kernel - stride  # left context so the last window ends at the last step
        self.conv = nn.Conv1d(width, config.model_size, kernel, stride=stride)
        self.token = nn.Parameter(torch.randn(1, 1, config.model_size) * 0.02)
        self.positions = nn.Parameter(torch.randn(1, -(-max_length // stride) + 1, config.model_size) * 0.02)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, T, width), (B, T) valid -> (B, ceil(T / stride) + 1, d_m) and its mask (the class token
        and every window holding a real step are valid)."""
        right = -x.shape[1] % self.stride
        x = F.pad((x * mask[..., None]).transpose(1, 2), (self.pad, right))
        features = self.conv(x).transpose(1, 2)
        valid = F.pad(mask, (0, right)).reshape(len(mask), -1, self.stride).any(-1)
        tokens = torch.cat([self.token.expand(len(features), -1, -1), features], 1)
        tokens = tokens + self.positions[:, : tokens.shape[1]]
        return tokens, torch.cat([valid.new_ones(len(valid), 1), valid], 1)


class ObjectEmbedding(nn.Module):
    """An objects channel as one token per class: a learned embedding of the class plus a linear map
    of its box's first, last, lowest and highest values over the valid steps (a lifted cup's box
    rises, a bowl's stays); a learned class token first. Classes the scene lacks (a zero box
    throughout) are masked out."""

    def __init__(self, classes: int, config: RewardConfig) -> None:
        super().__init__()
        self.classes, self.relations = classes, config.object_relations
        self.project = nn.Linear(4 * BOX + 2 * self.relations, config.model_size)
        self.kinds = nn.Parameter(torch.randn(1, classes, config.model_size) * 0.02)
        self.token = nn.Parameter(torch.randn(1, 1, config.model_size) * 0.02)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, T, classes * 4), (B, T) valid -> (B, classes + 1, d_m) and its mask."""
        boxes = x.reshape(*x.shape[:2], self.classes, BOX)
        valid = mask[..., None, None]
        last = mask.long().sum(1).clamp_min(1) - 1
        summary = torch.cat(
            [
                boxes[:, 0],
                boxes[torch.arange(len(x)), last],
                boxes.masked_fill(~valid, float("inf")).amin(1),
                boxes.masked_fill(~valid, float("-inf")).amax(1),
            ],
            -1,
        )
        present = (boxes.abs() * valid).amax((1, 3)) > 0
        if self.relations:
            summary = torch.cat([summary, relations(boxes, mask, present)], -1)
        tokens = torch.cat([self.token.expand(len(x), -1, -1), self.project(summary) + self.kinds], 1)
        return tokens, torch.cat([present.new_ones(len(x), 1), present], 1)


def relations(boxes: torch.Tensor, mask: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
    """(B, T, classes, 4) boxes (ymin, xmin, ymax, xmax), (B, T) valid steps, (B, classes) present
    -> (B, classes, 2): how far each object's centre got from where it started, and how near it came
    to the centre of the object that got farthest (the mover: 0 for itself); 0 for absent classes."""
    centres = (boxes[..., :2] + boxes[..., 2:]) / 2
    valid = mask[..., None]
    moved = ((centres - centres[:, :1]).norm(dim=-1) * valid).amax(1) * present
    mover = centres[torch.arange(len(boxes)), :, moved.argmax(1)]  # (B, T, 2)
    gap = (centres - mover[:, :, None]).norm(dim=-1).masked_fill(~valid, float("inf")).amin(1)
    return torch.stack([moved, gap * present], -1)


def frame_planes(frames: torch.Tensor, keep: int, motion: bool) -> torch.Tensor:
    """A trajectory's last `keep` uint8 frames (N, 3, h, w) as the CNN's input planes in [0, 1], with
    `motion` also their difference from the trajectory's first frame, in [-1, 1]: (N, 3 or 6, h, w)."""
    planes = frames[-keep:].float() / 255
    if not motion:
        return planes
    return torch.cat([planes, planes - frames[0].float() / 255], 1)


class FrameEncoder(nn.Module):
    """An image channel's small CNN: input planes (N, 3 or 6, h, w) -> (N, image_features). A 4x4 patch
    convolution, two stride-2 convolutions, then the last feature map flattened (`grid`: where things
    are) or max-pooled per channel (`max`: what is there), and a linear map. Sized by measurement:
    1,600 72x128 frames forward and backward take 0.4 s on this CPU, 4.7 s with a 5x5 stride-2 first
    layer of 16 channels."""

    def __init__(self, config: RewardConfig) -> None:
        super().__init__()
        planes = 6 if config.image_motion else 3
        self.convolutions = nn.Sequential(
            nn.Conv2d(planes, 8, 4, stride=4),
            nn.ReLU(),
            nn.Conv2d(8, 16, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=2, padding=1),
            nn.ReLU(),
        )
        self.pool = (
            nn.Flatten(1)
            if config.image_pooling == "grid"
            else nn.Sequential(nn.AdaptiveMaxPool2d(1), nn.Flatten(1))
        )
        with torch.no_grad():
            cells = self.pool(self.convolutions(torch.zeros(1, planes, *config.image_size))).shape[1]
        self.project = nn.Linear(cells, config.image_features)

    def forward(self, planes: torch.Tensor) -> torch.Tensor:
        return self.project(self.pool(self.convolutions(planes)))


class AttentionBlock(nn.Module):
    """Multi-head attention from `query` to `source` (cross-modal, or self when they are the same),
    residual and LayerNorm, then a two-layer GELU feed-forward with its own residual and norm."""

    def __init__(self, width: int, source_width: int, config: RewardConfig) -> None:
        super().__init__()
        # no dropout on the attention weights: it forces PyTorch's slow attention path (the MC
        # spread comes from the feed-forward and head dropout)
        self.attention = nn.MultiheadAttention(
            width,
            config.heads,
            kdim=source_width,
            vdim=source_width,
            batch_first=True,
        )
        self.norm1, self.norm2 = nn.LayerNorm(width), nn.LayerNorm(width)
        hidden = width * config.feedforward_factor
        self.feedforward = nn.Sequential(
            nn.Linear(width, hidden), nn.GELU(), nn.Dropout(config.dropout), nn.Linear(hidden, width)
        )

    def forward(self, query: torch.Tensor, source: torch.Tensor, source_mask: torch.Tensor) -> torch.Tensor:
        attended, _ = self.attention(query, source, source, key_padding_mask=~source_mask, need_weights=False)
        z = self.norm1(query + attended)
        return self.norm2(z + self.feedforward(z))


class RoutedTransformer(nn.Module):
    """Channels attend to the channels the routing matrix names (eq. 6.1-6.2); each channel's
    concatenated cross outputs go through self-attention; the class tokens are pooled and
    concatenated (d_m * sum(R) values) and a two-layer MLP gives the reward."""

    def __init__(
        self, widths: dict[str, int], config: RewardConfig, images: list[str], objects: list[str] = ()
    ) -> None:
        super().__init__()
        self.names = list(widths)
        self.routing = [[j for j, on in enumerate(row) if on] for row in config.channel_routing()]
        d = config.model_size
        lengths = {name: config.max_length for name in self.names}
        strides = {name: config.stride for name in self.names}
        lengths[LANGUAGE], strides[LANGUAGE] = config.max_tokens, 1
        for name in images:  # already one frame in `image_every`
            lengths[name], strides[name] = -(-config.max_length // config.image_every), 1
        self.embed = nn.ModuleDict(
            {
                n: ObjectEmbedding(widths[n] // BOX, config)
                if n in objects
                else ChannelEmbedding(widths[n], config, lengths[n], strides[n])
                for n in self.names
            }
        )
        self.cross = nn.ModuleDict(
            {
                f"{self.names[i]}<-{self.names[j]}": AttentionBlock(d, d, config)
                for i, row in enumerate(self.routing)
                for j in row
            }
        )
        self.self_attention = nn.ModuleDict(
            {
                self.names[i]: AttentionBlock(d * len(row), d * len(row), config)
                for i, row in enumerate(self.routing)
            }
        )
        pooled = d * sum(len(row) for row in self.routing)
        self.head = nn.Sequential(
            nn.Linear(pooled, config.mlp_hidden),
            nn.GELU(),
            nn.Dropout(config.dropout),
            nn.Linear(config.mlp_hidden, 1),
        )

    def channel_tokens(self, inputs: dict[str, tuple[torch.Tensor, torch.Tensor]]) -> dict[str, torch.Tensor]:
        """Each channel's pooled class token after its cross and self attention: (B, d_m * gamma)."""
        embedded = {n: self.embed[n](*inputs[n]) for n in self.names}
        pooled = {}
        for i, row in enumerate(self.routing):
            target, _ = embedded[self.names[i]]
            crossed = [
                self.cross[f"{self.names[i]}<-{self.names[j]}"](target, *embedded[self.names[j]]) for j in row
            ]
            y = torch.cat(crossed, -1)
            pooled[self.names[i]] = self.self_attention[self.names[i]](y, y, embedded[self.names[i]][1])[:, 0]
        return pooled

    def forward(self, inputs: dict[str, tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
        tokens = self.channel_tokens(inputs)
        return self.head(torch.cat([tokens[n] for n in self.names], -1))[:, 0]


class RewardPolicy(Policy):
    """R(trajectory, sentence): how well a trajectory matches a description (higher is better)."""

    name = "reward"
    config_class = RewardConfig

    def __init__(self, config: RewardConfig, stats: dict | None = None) -> None:
        super().__init__(config, stats)
        missing = [k for k in config.input_features if k not in config.feature_shapes]
        if missing:
            raise ValueError(f"reward config lacks feature_shapes for {missing}; train it on a dataset")
        self.processor = ChannelNormalizer(channel_parts(config, config.feature_shapes), stats, config)
        self.sentences = SentenceFeatures(config)
        widths = {LANGUAGE: self.sentences.width, **self.processor.widths()}
        self.frame_encoders = nn.ModuleDict({name: FrameEncoder(config) for name in self.processor.images})
        widths.update({name: config.image_features for name in self.processor.images})
        if config.language_encoder == "learned":
            vocabulary = wordpiece_tokenizer().get_vocab_size()
            self.token_embedding = nn.Embedding(vocabulary, config.learned_embedding_size)
            widths[LANGUAGE] = config.learned_embedding_size
        self.model = RoutedTransformer(widths, config, self.processor.images, self.processor.objects)

    # --- scoring -----------------------------------------------------------------------------------
    def _language(self, texts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        features, mask = self.sentences.batch(texts)
        if self.config.language_encoder == "learned":
            features = self.token_embedding(features[..., 0].long())
        return features, mask

    def score_channels(self, channels: list[dict[str, torch.Tensor]], texts: list[str]) -> torch.Tensor:
        """Rewards (B,) of normalized trajectories (each {channel: (T, width)}) against sentences."""
        if len(channels) != len(texts):
            raise ValueError(f"{len(channels)} trajectories but {len(texts)} sentences")
        inputs = {LANGUAGE: self._language(texts)}
        for name in self.processor.parts:
            if name in self.processor.images:
                inputs[name] = self._image_features(name, [c[name] for c in channels])
            else:
                inputs[name] = pad_sequences([c[name][-self.config.max_length :] for c in channels])
        return self.model(inputs)

    def _image_features(self, name: str, sequences: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Per trajectory its frames through the CNN, padded: each distinct sequence once (a training
        batch scores every trajectory against two sentences)."""
        keep = -(-self.config.max_length // self.config.image_every)
        unique = {id(s): frame_planes(s, keep, self.config.image_motion) for s in sequences}
        encoded = self.frame_encoders[name](torch.cat(list(unique.values())))
        by_id = dict(zip(unique, encoded.split([len(s) for s in unique.values()]), strict=True))
        return pad_sequences([by_id[id(s)] for s in sequences])

    def score(
        self, trajectories: list[dict[str, Any]], texts: list[str], batch_size: int = 256
    ) -> np.ndarray:
        """Rewards of raw trajectories ({feature: (T, dim)}) against sentences, in batches, eval mode."""
        return self._score_batched([self.processor(t) for t in trajectories], texts, batch_size).numpy()

    def _score_batched(
        self, channels: list[dict[str, torch.Tensor]], texts: list[str], batch_size: int = 256
    ) -> torch.Tensor:
        """`score_channels` in eval mode, without gradients, `batch_size` pairs at a time."""
        self.eval()
        with torch.no_grad():
            out = [
                self.score_channels(channels[i : i + batch_size], texts[i : i + batch_size])
                for i in range(0, len(channels), batch_size)
            ]
        return torch.cat(out) if out else torch.zeros(0)

    def predict(self, observation: Any, samples: int = 1) -> Prediction:
        """The reward of one (trajectory, sentence): `observation` is (trajectory, sentence) or a dict
        of the trajectory's features with the sentence under `task`. With samples > 1 the dropout
        stays on and the spread over that many copies comes back."""
        if isinstance(observation, tuple):
            trajectory, text = observation
        else:
            trajectory = {k: v for k, v in observation.items() if k != TASK}
            text = observation.get(TASK, "")
        channels = self.processor(trajectory)
        self.train(samples > 1)
        with torch.no_grad():
            rewards = self.score_channels([channels] * samples, [text] * samples)
        self.eval()
        return Prediction(
            mean=rewards.mean(), std=rewards.std() if samples > 1 else torch.zeros(()), samples=rewards
        )

    # --- training ----------------------------------------------------------------------------------
    def forward(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        """Eq. 6.3 on pairs (tau_a, v_a), (tau_b, v_b): -log sigma(R(a, v_a) - R(b, v_a)) and
        -log sigma(R(b, v_b) - R(a, v_b)), averaged; `symmetric`: half that plus half the mean of
        -log sigma(R(a, v_a) - R(a, v_b)) and -log sigma(R(b, v_b) - R(b, v_a)); or (ablation) MSE
        to +1 / -1."""
        a, b, va, vb = batch["a"], batch["b"], batch["text_a"], batch["text_b"]
        n = len(a)
        # a's scene's alternative instructions (scene_negatives), below a's own sentence: scored in
        # the same batch as the pairs
        alternatives = batch.get("text_alternative") or []
        rows = [i for i, text in enumerate(alternatives) if text]
        rewards = self.score_channels(
            a + b + b + a + [a[i] for i in rows], va + va + vb + vb + [alternatives[i] for i in rows]
        )
        r_a_va, r_b_va, r_b_vb, r_a_vb, r_alternative = rewards.split([n, n, n, n, len(rows)])
        if self.config.loss in ("contrastive", "symmetric"):
            loss = 0.5 * (-F.logsigmoid(r_a_va - r_b_va).mean() - F.logsigmoid(r_b_vb - r_a_vb).mean())
        if self.config.loss == "symmetric":  # and each trajectory's own sentence above the other's
            sentences = -F.logsigmoid(r_a_va - r_a_vb).mean() - F.logsigmoid(r_b_vb - r_b_va).mean()
            loss = 0.5 * loss + 0.25 * sentences
        if rows and self.config.loss != "mse":
            loss = loss + 0.25 * -F.logsigmoid(r_a_va[rows] - r_alternative).mean()
        if self.config.loss == "mse":
            matching, other = torch.cat([r_a_va, r_b_vb]), torch.cat([r_b_va, r_a_vb, r_alternative])
            loss = 0.5 * (((matching - 1) ** 2).mean() + ((other + 1) ** 2).mean())
        accuracy = 0.5 * ((r_a_va > r_b_va).float().mean() + (r_b_vb > r_a_vb).float().mean())
        return {"loss": loss, "pair_accuracy": accuracy.detach()}

    def select_samples(self, dataset, split: str) -> PairSamples:
        """One pair per episode of the split (see PairSamples)."""
        for key in [*self.config.output_features] + (
            [self.config.prefix_key] if self.config.prefix_key else []
        ):
            if key not in dataset.table.columns:
                raise DatasetError(f"{dataset.table.root} has no {key!r} to pair behaviours by")
        fit = not self.processor.fitted  # a new model's difference ranges come from its training split
        if fit and split != "train":
            raise DatasetError("the training split is read first: it fits the difference channels' ranges")
        episodes = read_episodes(dataset, self.config, self.processor, fit=fit)
        return PairSamples(episodes, self.config, random=split == "train")

    # --- offline evaluation ------------------------------------------------------------------------
    def behaviour_scores(
        self, samples: PairSamples, descriptions: dict[int, list[str]] | None = None, own: bool = True
    ) -> dict[str, Any]:
        """Every whole episode of `samples` scored against one description of each behaviour: its
        own description for its own behaviour (unless `own` is False), and otherwise one drawn
        (seeded) from `descriptions` (default: the descriptions of the split's episodes of that
        behaviour). Returns rewards (episodes, classes), the classes and each episode's behaviour."""
        if descriptions is None:
            descriptions = {
                c: [samples.episodes[i].sentence for i in idx] for c, idx in samples.by_class.items()
            }
        generator = torch.Generator().manual_seed(self.config.seed)
        classes = sorted(descriptions)
        channels, sentences = [], []
        for episode in samples.episodes:
            for c in classes:
                pool = descriptions[c]
                drawn = pool[int(torch.randint(len(pool), (), generator=generator))]
                channels.append(episode.channels)
                sentences.append(episode.sentence if own and c == episode.behaviour else drawn)
        rewards = self._score_batched(channels, sentences).reshape(len(samples.episodes), len(classes))
        behaviour = np.array([e.behaviour for e in samples.episodes])
        return {"classes": classes, "rewards": rewards.numpy(), "behaviour": behaviour}

    def prefix_scores(self, samples: PairSamples, text: str) -> tuple[np.ndarray, np.ndarray]:
        """Every `stride`-th prefix of each episode of `samples` (lengths 1, 1 + stride, ..., and
        the whole episode) scored against `text`, and each prefix's class so far: what a reward
        that rescores a growing trajectory sees."""
        channels, so_far = [], []
        for episode in samples.episodes:
            if episode.so_far is None:
                raise DatasetError(
                    f"prefix scores need a per-frame class so far ({self.config.prefix_key!r})"
                )
            lengths = sorted({*range(1, episode.length + 1, self.config.stride), episode.length})
            channels += [episode.cut(n, self.config.image_every) for n in lengths]
            so_far += [int(episode.so_far[n - 1]) for n in lengths]
        rewards = self._score_batched(channels, [text] * len(channels)).numpy()
        return rewards, np.array(so_far)

    def aspect_scores(self, samples: PairSamples) -> dict[str, np.ndarray] | None:
        """Every whole episode of `samples` scored against the matching and the non-matching
        description of each aspect its suite's counterfactuals offer ({aspect: (episodes, 2)}); None
        when the suite offers none (mountaincar)."""
        from mmhub.envs import get_suite

        channels, texts, aspects = [], [], []
        for episode in samples.episodes:
            suite = episode.record.get("suite")
            pairs = get_suite(suite).counterfactual_descriptions(episode.record) if suite else {}
            for aspect, sentences in pairs.items():
                channels += [episode.channels] * 2
                texts += list(sentences)
                aspects.append(aspect)
        if not aspects:
            return None
        rewards = self._score_batched(channels, texts).numpy().reshape(-1, 2)
        names = np.array(aspects)
        return {aspect: rewards[names == aspect] for aspect in dict.fromkeys(aspects)}

    def evaluate_offline(self, samples: PairSamples) -> dict[str, float]:
        from .analysis import aspect_metrics, separation_metrics

        aspects = self.aspect_scores(samples)
        if aspects is not None:
            return aspect_metrics(aspects)
        return separation_metrics(self.behaviour_scores(samples), self.config.behaviour_names)

    def report_offline(self, samples: PairSamples, report, out: Path) -> None:
        from .analysis import aspect_groups, aspect_table, behaviour_groups, separation_table, violin_figure

        aspects = self.aspect_scores(samples)
        if aspects is not None:
            report.tables.append(aspect_table(aspects, "held-out episodes"))
            violin_figure(
                report,
                out,
                aspect_groups(aspects),
                "reward_separation.png",
                xlabel="the descriptions differ in",
            )
            return
        scores = self.behaviour_scores(samples)
        report.tables.append(separation_table(scores, self.config.behaviour_names, "held-out episodes"))
        violin_figure(
            report, out, behaviour_groups(scores, self.config.behaviour_names), "reward_separation.png"
        )
