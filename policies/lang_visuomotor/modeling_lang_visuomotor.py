"""The language-conditioned visuomotor policy of research chapter 4 (section 4.3).

Semantic model: the instruction's words (frozen GloVe rows) -> GRU -> sentence embedding s; each of
the 6 candidate objects f_i = (class, box) gets a_i = w^T [tanh(W[f_i; s] + b) * sigmoid(W'[f_i; s]
+ b')], softmax over the slots that hold an object; e' = sum_i a_i f_i and the task embedding
e = ReLU(W_e[e'; s] + b_e), joined by the start joints r_0.

Control model: a GRU over the robot state gives h_t; from [e; r_0; h_t] three dense layers give the
motor primitive's weights W_t (7 values x 11 Gaussian kernels) and a head the phase reached; a head
on the task alone gives the phase progression Delta (episode length / max_length), whose dropout is
the Monte Carlo uncertainty. As in the research's code the action is read one predicted step on,
phi_t = phase reached + 1 / (max_length * Delta): a_t = sum_b psi_b(phi_t) W_t[:, b], and the
primitive holds the whole remaining trajectory phi_t..1. As in the research's code the GRU free-runs:
after the start state it reads the joints its own last action commanded, in training and acting.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from mmhub.policies.detector.modeling_detector import load_detector
from torch import nn

from mmhub.errors import DatasetError
from mmhub.policy import Policy, Prediction

from .configuration_lang_visuomotor import (
    ACTION,
    ATTENTION_TARGET,
    DETECTIONS,
    IMAGE,
    OBJECTS,
    PHASE,
    STATE,
    TARGET,
    TASK,
    LangVisuomotorConfig,
)
from .processor_lang_visuomotor import (
    GLOVE_DIM,
    EpisodeSamples,
    Instruction,
    RobotNormalizer,
    candidate_features,
    candidate_width,
    detected_candidates,
    encode_instruction,
    gaussian_basis,
    glove,
)

CANDIDATE = 5  # class and box per detection
FUTURE_GRID = 2048  # phase points the predicted future is interpolated from (steps of <= 0.0005)


class SemanticModel(nn.Module):
    """Instruction and candidate objects -> task embedding e and the attention logits."""

    def __init__(self, config: LangVisuomotorConfig, glove_matrix: torch.Tensor) -> None:
        super().__init__()
        # frozen and rebuilt from the pinned package, so it stays out of model.safetensors
        self.register_buffer("glove", glove_matrix, persistent=False)
        self.sentence = nn.GRU(GLOVE_DIM, config.sentence_size, batch_first=True)
        self.gated = config.attention == "gated"
        feature = candidate_width(config.num_classes, config.class_encoding)
        width = feature + config.sentence_size
        if self.gated:
            self.attention_tanh = nn.Linear(width, config.attention_size)
            self.attention_gate = nn.Linear(width, config.attention_size)
            self.attention_score = nn.Linear(config.attention_size, 1, bias=False)
            self.embedding = nn.Linear(width, config.task_size)
        else:  # the ablation: every candidate at once through one dense layer, no attention
            everything = config.slots * feature + config.sentence_size
            self.feedforward = nn.Linear(everything, config.attention_size)
            self.embedding = nn.Linear(config.attention_size + config.sentence_size, config.task_size)

    def sentence_embedding(self, rows: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """s: the GRU's output after the last word read (padding after it is not read)."""
        outputs, _ = self.sentence(self.glove[rows])
        return outputs[torch.arange(len(rows)), lengths - 1]

    def forward(
        self, rows: torch.Tensor, lengths: torch.Tensor, candidates: torch.Tensor, present: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        s = self.sentence_embedding(rows, lengths)
        # empty slots get no attention, unless no slot holds an object (then none is left out)
        keep = present | ~present.any(-1, keepdim=True)
        if not self.gated:  # uniform "attention" over the objects, for the reports
            logits = torch.zeros(keep.shape, device=s.device).masked_fill(~keep, float("-inf"))
            mixed = F.relu(self.feedforward(torch.cat([candidates.flatten(1), s], -1)))
            return F.relu(self.embedding(torch.cat([mixed, s], -1))), logits
        x = torch.cat([candidates, s[:, None].expand(-1, candidates.shape[1], -1)], -1)
        gated = torch.tanh(self.attention_tanh(x)) * torch.sigmoid(self.attention_gate(x))
        logits = self.attention_score(gated)[..., 0].masked_fill(~keep, float("-inf"))
        attended = (logits.softmax(-1)[..., None] * candidates).sum(1)  # e'
        return F.relu(self.embedding(torch.cat([attended, s], -1))), logits


class ControlModel(nn.Module):
    """Robot state GRU, and the heads for the primitive's weights, the phase and the progression."""

    def __init__(self, config: LangVisuomotorConfig, state_dim: int, dofs: int, task_dim: int) -> None:
        super().__init__()
        self.dofs, self.kernels, self.dropout = dofs, config.basis_functions, config.dropout
        self.robot = nn.GRU(state_dim, config.robot_state_size, batch_first=True)
        width, size = task_dim + config.robot_state_size, dofs * config.basis_functions
        self.weights = nn.Sequential(  # three dense layers as wide as W, as the research's code
            nn.Linear(width, size), nn.ReLU(), nn.Linear(size, size), nn.ReLU(), nn.Linear(size, size)
        )
        self.phase = nn.Sequential(
            nn.Linear(width, config.phase_hidden), nn.ReLU(), nn.Linear(config.phase_hidden, 1)
        )
        first, second = config.progression_sizes
        self.progression_in = nn.Linear(task_dim, first)
        self.progression_hidden = nn.Linear(first, second)
        self.progression_out = nn.Linear(second, 1)

    def primitive(self, task: torch.Tensor, robot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """From the task (..., task_dim) and h_t (..., H): W_t (..., dofs, kernels) and the phase
        reached (...), in (0, 1)."""
        x = torch.cat([task, robot], -1)
        weights = self.weights(x).reshape(*x.shape[:-1], self.dofs, self.kernels)
        return weights, torch.sigmoid(self.phase(x))[..., 0]

    def progression(self, task: torch.Tensor, sample: bool) -> torch.Tensor:
        """Delta in (0, 1): the sub-task's length as a fraction of max_length; dropout when `sample`."""
        x = F.dropout(F.relu(self.progression_in(task)), self.dropout, training=sample)
        return torch.sigmoid(self.progression_out(F.relu(self.progression_hidden(x))))[..., 0]


class RecurrentController(nn.Module):
    """The ablation's controller (the research's Table 4.1 "RNN controller"; with feed-forward
    attention its Table 4.3 "Full RNN"): three LSTM layers over [task; state_t] and a dense layer
    that predicts the next joint targets, with no primitive, phase or progression."""

    def __init__(self, config: LangVisuomotorConfig, state_dim: int, dofs: int, task_dim: int) -> None:
        super().__init__()
        self.lstm = nn.LSTM(task_dim + state_dim, config.rnn_size, num_layers=3, batch_first=True)
        self.out = nn.Linear(config.rnn_size, dofs)

    def forward(
        self, task: torch.Tensor, states: torch.Tensor, hidden: tuple | None = None
    ) -> tuple[torch.Tensor, tuple]:
        """task (B, task_dim), normalized states (B, T, state_dim) -> actions (B, T, dofs), state."""
        x = torch.cat([task[:, None].expand(-1, states.shape[1], -1), states], -1)
        outputs, hidden = self.lstm(x, hidden)
        return self.out(outputs), hidden


@dataclass
class Rollout:
    """One pass over whole episodes (B, T): everything the losses compare with the demonstration
    (the RNN controller has no primitive: weights, phase and progression are None)."""

    weights: torch.Tensor | None  # (B, T, dofs, kernels), in normalized action units
    phase: torch.Tensor | None  # (B, T): phi_t, where each step's action is read
    progression: torch.Tensor | None  # (B,): Delta
    actions: torch.Tensor  # (B, T, dofs), normalized
    attention_logits: torch.Tensor  # (B, slots)


@dataclass
class Subtask:
    """What acting keeps from the first step of a sub-task on."""

    instruction: Instruction
    detections: torch.Tensor  # (slots, 5)
    task: torch.Tensor  # (1, task_dim): [e; r_0]
    attention: torch.Tensor  # (slots,)
    hidden: torch.Tensor | tuple | None = None  # the robot GRU's (or the RNN controller's) state
    command: torch.Tensor | None = None  # the last action: what a free-running GRU reads next


def episode_steps(batch: dict[str, Any]) -> int:
    """Steps up to the end of the batch's longest episode (its windows are padded to max_length)."""
    padding = batch.get(f"{STATE}_is_pad")
    return batch[STATE].shape[1] if padding is None else max(int((~padding.bool()).sum(1).max()), 1)


def fed_state(action: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
    """The state a free-running robot GRU reads: the joints the last action commanded, and the
    gripper opening as measured (the action holds a gripper command instead, in other units)."""
    return torch.cat([action[..., :-1], state[..., -1:]], -1)


def copy_std(x: torch.Tensor) -> torch.Tensor:
    """The sample std over the copies (dim 0), two-pass: several times faster on the CPU than
    torch's std for a few hundred copies."""
    return ((x - x.mean(0)).square().sum(0) / (len(x) - 1)).sqrt()


def masked_mean(value: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return (value * mask).sum() / mask.sum().clamp_min(1)


class LangVisuomotorPolicy(Policy):
    """Instruction + detected objects + joints -> joint targets through a predicted motor primitive."""

    name = "lang_visuomotor"
    config_class = LangVisuomotorConfig

    def __init__(self, config: LangVisuomotorConfig, stats: dict | None = None) -> None:
        super().__init__(config, stats)
        missing = [k for k in (STATE, ACTION, OBJECTS) if k not in config.feature_shapes]
        if missing:
            raise ValueError(
                f"lang_visuomotor config lacks feature_shapes for {missing}; train it on a tabletop dataset"
            )
        state_dim, dofs = config.feature_shapes[STATE][0], config.feature_shapes[ACTION][0]
        if len(config.dof_weights) != dofs:
            raise ValueError(f"dof_weights has {len(config.dof_weights)} values; the action has {dofs}")
        if config.feature_shapes[OBJECTS] != [CANDIDATE * config.slots]:
            raise ValueError(
                f"{OBJECTS} has shape {config.feature_shapes[OBJECTS]}; {config.slots} slots of "
                f"(class, box) need [{CANDIDATE * config.slots}]"
            )
        self.vocabulary, matrix = glove(config.vocabulary_size)
        self.processor = RobotNormalizer(config.feature_shapes, stats)
        self.semantic = SemanticModel(config, matrix)
        task_dim = config.task_size + state_dim
        controller = ControlModel if config.controller == "primitive" else RecurrentController
        self.control = controller(config, state_dim, dofs, task_dim)
        centres = torch.linspace(0.0, config.basis_end, config.basis_functions)
        self.register_buffer("centres", centres, persistent=False)  # fixed by the config
        self.register_buffer("dof_weights", torch.tensor(config.dof_weights), persistent=False)
        self._instructions: dict[str, Instruction] = {}
        self._loaded: dict[str, Policy] = {}  # the detector, kept out of this model's weights
        self.reset()

    # --- the model ---------------------------------------------------------------------------------
    def instruction(self, text: str) -> Instruction:
        """`text` as GloVe rows (cached per instruction); a ValueError naming it when it is unusable."""
        if text not in self._instructions:
            self._instructions[text] = encode_instruction(text, self.vocabulary, self.config.max_words)
        return self._instructions[text]

    def task_embedding(
        self, instructions: list[Instruction], detections: torch.Tensor, start: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """[e; r_0] (B, task_dim) and the attention logits (B, slots), from the instructions, the
        (B, slots, 5) detections and the raw start joints (B, state_dim)."""
        rows = torch.tensor([i.rows for i in instructions], dtype=torch.long, device=start.device)
        lengths = torch.tensor([i.length for i in instructions], dtype=torch.long, device=start.device)
        candidates, present = candidate_features(
            detections, self.config.num_classes, self.config.class_encoding
        )
        embedding, logits = self.semantic(rows, lengths, candidates, present)
        return torch.cat([embedding, self.processor.state(start)], -1), logits

    def phase_step(self, progression: torch.Tensor) -> torch.Tensor:
        """Phase gained per step: 1 / (max_length * Delta), i.e. 1 / length."""
        length = self.config.max_length
        return 1.0 / (length * progression.clamp_min(1.0 / length))

    def primitive_actions(self, weights: torch.Tensor, phase: torch.Tensor) -> torch.Tensor:
        """sum_b psi_b(phi) W[:, b]: weights (..., dofs, kernels) at phases (...) -> (..., dofs)."""
        basis = gaussian_basis(phase, self.centres, self.config.basis_variance)
        # a matrix product: broadcasting basis x weights would build (..., dofs, kernels) first
        return torch.einsum("...k,...dk->...d", basis, weights)

    def rollout(self, batch: dict[str, Any]) -> Rollout:
        """Whole episodes: the controller fed the demonstrated states (teacher forcing), or, free
        running, from the demonstrated start on the joints its own last action commanded."""
        states = batch[STATE].float()[:, : episode_steps(batch)]
        detections = self._batch_detections(batch)[0]
        instructions = [self.instruction(text) for text in batch[TASK]]
        task, logits = self.task_embedding(instructions, detections, states[:, 0])
        if self.config.controller == "rnn":
            if self.config.feedback == "free_running":
                actions = self._free_running(states, lambda fed, hidden: self.control(task, fed, hidden))[0]
            else:
                actions, _ = self.control(task, self.processor.state(states))
            return Rollout(None, None, None, actions, logits)
        progression = self.control.progression(task, sample=self.training)
        step = self.phase_step(progression)

        def primitive_step(fed: torch.Tensor, hidden):
            robot, hidden = self.control.robot(fed, hidden)
            weights, reached = self.control.primitive(task[:, None].expand(-1, fed.shape[1], -1), robot)
            phase = reached + step[:, None]
            return self.primitive_actions(weights, phase), hidden, weights, phase

        if self.config.feedback == "free_running":
            actions, weights, phase = self._free_running(states, primitive_step)
        else:
            actions, _, weights, phase = primitive_step(self.processor.state(states), None)
        return Rollout(weights, phase, progression, actions, logits)

    def _free_running(self, states: torch.Tensor, step_fn) -> list[torch.Tensor]:
        """The research's training recipe: the recurrent controller reads the start state, then at
        each step the state its own last action commanded (`fed_state`), so training meets its own
        errors as acting does. `step_fn(normalized states (B, 1, D), hidden)` returns the normalized
        actions (B, 1, dofs), the hidden state and any further outputs; each is stacked over time."""
        fed, hidden, outputs = states[:, :1], None, []
        for t in range(states.shape[1]):
            actions, hidden, *rest = step_fn(self.processor.state(fed), hidden)
            outputs.append((actions, *rest))
            if t + 1 < states.shape[1]:
                fed = fed_state(self.processor.action_values(actions), states[:, t + 1 : t + 2])
        return [torch.cat(parts, 1) for parts in zip(*outputs, strict=True)]

    def forward(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        c = self.config
        out = self.rollout(batch)
        steps = out.actions.shape[1]  # the longest episode of the batch: the rest is padding
        valid = ~batch[f"{STATE}_is_pad"].bool()[:, :steps]
        lengths = valid.sum(1).float()
        demonstrated = self.processor.action(batch[ACTION][:, :steps])
        error = ((out.actions - demonstrated) ** 2 * self.dof_weights).mean(-1)
        parts = {"trajectory": masked_mean(error, valid)}
        if out.weights is not None:  # the primitive's own losses
            parts["phase"] = masked_mean((out.phase - batch[PHASE].float()[:, :steps, 0]) ** 2, valid)
            parts["smoothness"] = masked_mean(
                ((out.weights[:, 1:] - out.weights[:, :-1]) ** 2).mean((-2, -1)), valid[:, 1:] & valid[:, :-1]
            )
            parts["progression"] = ((out.progression - lengths / c.max_length) ** 2).mean()
            phase = batch[PHASE].float()[:, :steps, 0]
            parts["future"] = self._future_loss(out.weights, phase, demonstrated, valid)
        labels = self._batch_detections(batch)[1]
        accuracy = torch.zeros(())
        if c.attention == "gated":
            parts["attention"], accuracy = self._attention_loss(out.attention_logits, labels)
        weights = {
            "attention": c.attention_weight,
            "trajectory": c.trajectory_weight,
            "phase": c.phase_weight,
            "smoothness": c.smoothness_weight,
            "progression": c.progression_weight,
            "future": c.future_weight,
        }
        loss = sum((weights[k] * v for k, v in parts.items() if weights[k] > 0), torch.zeros(()))
        return {"loss": loss, **{k: v.detach() for k, v in parts.items()}, "attention_accuracy": accuracy}

    def _future_loss(
        self, weights: torch.Tensor, phase: torch.Tensor, demonstrated: torch.Tensor, valid: torch.Tensor
    ) -> torch.Tensor:
        """The weights (B, T, dofs, kernels) of every `future_stride`-th step t read at the
        demonstrated phases (B, T) of the steps s >= t, against the demonstrated actions there: what
        the primitive of step t says of the rest of the sub-task (`predict`'s future trajectory)."""
        starts = torch.arange(0, weights.shape[1], self.config.future_stride, device=weights.device)
        future = self.primitive_actions(weights[:, starts, None], phase[:, None])  # (B, starts, T, dofs)
        error = ((future - demonstrated[:, None]) ** 2 * self.dof_weights).mean(-1)
        later = torch.arange(weights.shape[1], device=weights.device)[None] >= starts[:, None]
        return masked_mean(error, valid[:, None, :] & valid[:, starts, None] & later[None])

    def _batch_detections(self, batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor]:
        """The candidates (B, slots, 5) and attention labels (B,): those `select_samples` computed, or
        straight from the ground truth of the batch's first frame."""
        if DETECTIONS in batch:
            return batch[DETECTIONS].float(), batch[ATTENTION_TARGET].long().reshape(-1)
        if self.config.detections != "ground_truth":
            raise ValueError(
                f"batches need the {DETECTIONS!r} that select_samples computes with the detector"
            )
        objects = batch[OBJECTS].float()
        return objects.reshape(len(objects), self.config.slots, CANDIDATE), batch[TARGET].long().reshape(-1)

    def _attention_loss(
        self, logits: torch.Tensor, target: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Cross-entropy of the attention against the target's candidate, over episodes that have one
        (a label on an empty slot counts as none); and how often the attention's peak is on it."""
        labelled = (target >= 0) & torch.isfinite(logits.gather(1, target.clamp_min(0)[:, None])[:, 0])
        if not labelled.any():
            zero = torch.zeros((), device=logits.device)
            return zero, zero
        loss = F.cross_entropy(logits[labelled], target[labelled])
        accuracy = (logits[labelled].argmax(-1) == target[labelled]).float().mean()
        return loss, accuracy

    # --- acting ------------------------------------------------------------------------------------
    @property
    def _reads_command(self) -> bool:
        return self.config.feedback == "free_running" and self.config.acting_feedback == "command"

    def reset(self) -> None:
        self._subtask: Subtask | None = None

    def _fed(self, sub: Subtask, state: torch.Tensor) -> torch.Tensor:
        """The controller's normalized input (1, 1, D) for this step: the measured state, or after
        the first step of a free-running policy the joints it commanded last (`fed_state`)."""
        fed = state if sub.command is None or not self._reads_command else fed_state(sub.command, state)
        return self.processor.state(fed)[None, None]

    @property
    def detector(self) -> Policy:
        if "detector" not in self._loaded:
            self._loaded["detector"] = load_detector(
                self.config.detector_run, self.config.suite, self.config.slots
            )
        return self._loaded["detector"]

    @torch.no_grad()
    def select_action(self, observation: dict[str, Any]) -> np.ndarray:
        return self.predict(observation).mean.numpy()

    @torch.no_grad()
    def predict(self, observation: dict[str, Any], samples: int = 1) -> Prediction:
        """One control step: the action's mean and spread over `samples` Monte Carlo dropout copies
        (one batch; deterministic when samples == 1). The first step after `reset()`, or a new
        instruction, starts a sub-task: its detections and task embedding are computed then, once.
        Extras: the future trajectory (mean, std and phase per coming step), the phase, the
        progression, the attention over the candidates, the candidates and the unknown words."""
        self.eval()
        text, state = self._instruction_text(observation), self._state(observation)
        if self._subtask is None or self._subtask.instruction.text != text:
            self._subtask = self._start_subtask(observation, text, state)
        sub = self._subtask
        if self.config.controller == "rnn":
            return self._rnn_step(sub, state, samples)
        robot, sub.hidden = self.control.robot(self._fed(sub, state), sub.hidden)
        weights, reached = self.control.primitive(sub.task, robot[:, 0])
        progression = self.control.progression(sub.task.expand(max(samples, 1), -1), sample=samples > 1)
        step = self.phase_step(progression)
        phase = reached + step
        actions = self.processor.action_values(self.primitive_actions(weights, phase))
        phases, future = self._future(weights, phase, step)
        spread = lambda x: copy_std(x) if samples > 1 else torch.zeros_like(x[0])  # noqa: E731
        extras = {
            "trajectory_mean": future.mean(0),
            "trajectory_std": spread(future),
            "trajectory_phase": phases.mean(0),
            "phase": float(phase.mean()),
            "phase_std": float(spread(phase)),
            "progression": float(progression.mean()),
            **self._subtask_extras(sub),
        }
        sub.command = actions.mean(0)
        return Prediction(mean=actions.mean(0), std=spread(actions), samples=actions, extras=extras)

    def _rnn_step(self, sub: Subtask, state: torch.Tensor, samples: int) -> Prediction:
        """The RNN controller's next joint targets: deterministic, so every copy is the same."""
        action, sub.hidden = self.control(sub.task, self._fed(sub, state), sub.hidden)
        action = self.processor.action_values(action[0, 0])
        sub.command = action
        copies = action.expand(max(samples, 1), -1)
        return Prediction(action, torch.zeros_like(action), copies, self._subtask_extras(sub))

    def _subtask_extras(self, sub: Subtask) -> dict[str, Any]:
        return {
            "attention": sub.attention,
            "detections": sub.detections,
            "objects_found": int((sub.detections[:, 0] > 0).sum()),
            "unknown_words": len(sub.instruction.unknown),
            "unknown": list(sub.instruction.unknown),
        }

    def _future(
        self, weights: torch.Tensor, phase: torch.Tensor, step: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The primitive's remaining trajectory: the phases (N, K) of the coming steps, advanced by
        each copy's progression until they reach 1 (as many steps as the slowest copy needs, at most
        max_length), and the actions there (N, K, dofs). The copies share W (only the progression
        has dropout), so the primitive is evaluated once on a fine phase grid and each copy's future
        read off it by linear interpolation: 250 copies x 300 steps of kernels would take longer
        than the control step may."""
        remaining = ((1 - phase) / step).ceil().clamp(0, self.config.max_length - 1)
        ahead = torch.arange(int(remaining.max()) + 1, device=phase.device)
        end = torch.maximum(phase, torch.ones_like(phase))
        phases = torch.minimum(phase[:, None] + ahead * step[:, None], end[:, None])
        low, high = phases.min(), phases.max()
        grid = torch.linspace(float(low), float(high), FUTURE_GRID, device=phase.device)
        curve = self.processor.action_values(self.primitive_actions(weights[0], grid))  # (grid, dofs)
        position = (phases - low) / (high - low).clamp_min(1e-12) * (FUTURE_GRID - 1)
        left = position.floor().long().clamp(0, FUTURE_GRID - 2)
        rows = lambda table: table.index_select(0, left.reshape(-1)).reshape(*left.shape, -1)  # noqa: E731
        future = torch.addcmul(rows(curve[:-1]), (position - left)[..., None], rows(curve.diff(dim=0)))
        return phases, future

    def _instruction_text(self, observation: dict[str, Any]) -> str:
        text = observation.get(TASK)
        if not isinstance(text, str):
            raise ValueError(f"lang_visuomotor needs the instruction as observation[{TASK!r}], got {text!r}")
        return text

    def _state(self, observation: dict[str, Any]) -> torch.Tensor:
        if STATE not in observation:
            raise KeyError(f"observation lacks {STATE!r}; it has {sorted(observation)}")
        state = torch.as_tensor(np.asarray(observation[STATE]), dtype=torch.float32)
        expected = tuple(self.config.feature_shapes[STATE])
        if tuple(state.shape) != expected or not torch.isfinite(state).all():
            raise ValueError(
                f"{STATE} must be {expected} finite values (the {self.config.suite} arm's joints and "
                f"gripper this policy was trained on), got shape {tuple(state.shape)}"
            )
        return state

    def _start_subtask(self, observation: dict[str, Any], text: str, state: torch.Tensor) -> Subtask:
        instruction = self.instruction(text)
        detections = self._observed_detections(observation)
        task, logits = self.task_embedding([instruction], detections[None], state[None])
        return Subtask(instruction, detections, task, logits.softmax(-1)[0])

    def _observed_detections(self, observation: dict[str, Any]) -> torch.Tensor:
        """(slots, 5) candidates: the env's ground-truth boxes, or the detector on the overview image."""
        if self.config.detections == "ground_truth":
            if OBJECTS not in observation:
                raise KeyError(f"detections=ground_truth reads observation[{OBJECTS!r}]; it is missing")
            objects = torch.as_tensor(np.asarray(observation[OBJECTS]), dtype=torch.float32)
            if objects.numel() != self.config.slots * CANDIDATE:
                raise ValueError(
                    f"{OBJECTS} must hold {self.config.slots} x 5 values, got {tuple(objects.shape)}"
                )
            detections = objects.reshape(self.config.slots, CANDIDATE)
        else:
            if IMAGE not in observation:
                raise KeyError(
                    f"detections=detector reads observation[{IMAGE!r}]; render the overview camera"
                )
            # a detector that finds nothing is a failure of the rollout, not of the caller's input:
            # the attention then spreads over all slots (`objects_found` says so in the extras)
            detections = self.detector.predict({IMAGE: observation[IMAGE]}).mean.float()
        if self.config.detections == "ground_truth" and not (detections[:, 0] > 0).any():
            raise ValueError(f"{OBJECTS} holds no object (every class id is 0)")
        return detections

    # --- data: one sample per episode ------------------------------------------------------------
    def select_samples(self, dataset, split: str) -> EpisodeSamples:
        """Each episode's first frame, whose windows span the episode (padded to max_length, the
        padding masked in the losses), with the candidates of that frame computed once: its ground
        truth, or the detector on its overview image."""
        table, c = dataset.table, self.config
        if table.suite != c.suite:
            raise DatasetError(
                f"lang_visuomotor is for suite {c.suite!r}; {table.root} is a {table.suite!r} dataset"
            )
        first = dataset.current_values("frame_index").reshape(-1) == 0
        samples = dataset.subset(torch.nonzero(first).reshape(-1))
        episodes = table.columns["episode_index"][samples.frames].reshape(-1).tolist()
        lengths = {e: len(table.episode_frames(e)) for e in episodes}
        too_long = sorted(e for e, n in lengths.items() if n > c.max_length)
        if too_long:
            longest = max(lengths.values())
            raise DatasetError(
                f"{table.root}: episodes {too_long} are longer than max_length={c.max_length} frames "
                f"(the longest has {longest}); train with --set max_length={longest}"
            )
        for frame, episode in zip(samples.frames.tolist(), episodes, strict=True):
            try:
                self.instruction(table.task(frame))
            except ValueError as error:
                raise DatasetError(f"{table.root}, episode {episode}: {error}") from error
        truth = samples.current_values(OBJECTS).float().reshape(-1, c.slots, CANDIDATE)
        target = samples.current_values(TARGET).long().reshape(-1)
        if c.detections == "ground_truth":
            return EpisodeSamples(samples, truth, target)
        return EpisodeSamples(
            samples, *detected_candidates(self.detector, samples, episodes, truth, target, split)
        )
