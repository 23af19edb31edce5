"""The deep predictive model: f(s_{t-5..t}, d_{t-5..t}) -> v_{t..t+20} (research eq. 2.1).

Two recurrent layers read the window of static taxels and dynamic channels, their outputs are
flattened and three dense layers separated by dropout predict the object's angle for the next 20
steps. Control is deterministic (dropout off); `predict(samples=500)` keeps dropout on for Monte
Carlo dropout. The controller (eq. 2.3) closes the gripper once the predicted angle `lookahead`
steps ahead, plus how far the object turns on after a close at its speed (forecast, or measured
from the model's recent current-angle estimates) and squeeze, reaches the target.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mmhub.datasets.loading import iterate_batches
from mmhub.policy import Policy, Prediction

from .configuration_dpm import (
    ANGLE,
    MIN_PAD_FORCE,
    REFERENCE_FORCE,
    REFERENCE_SPEED,
    STEP_SECONDS,
    TACTILE,
    DPMConfig,
)
from .processor_dpm import PADS, TAXELS, DPMProcessor

CLOSE = 255.0  # gripper command of a full grasp


class DPMPolicy(Policy):
    """Deep predictive model for slip control: tactile window -> next 20 object angles."""

    name = "dpm"
    config_class = DPMConfig

    def __init__(self, config: DPMConfig, stats: dict | None = None) -> None:
        super().__init__(config, stats)
        missing = [k for k in (TACTILE, ANGLE) if k not in config.feature_shapes]
        if missing:
            raise ValueError(f"dpm config lacks feature_shapes for {missing}; train it on a slip dataset")
        if not 0 <= config.lookahead <= config.horizon:
            raise ValueError(f"lookahead must be within 0..{config.horizon}, got {config.lookahead}")
        if config.velocity_steps > config.horizon:
            raise ValueError(
                f"velocity_steps must be within 1..{config.horizon}, got {config.velocity_steps}"
            )
        self.processor = DPMProcessor(config, stats)
        channels = int(np.prod(config.feature_shapes[TACTILE]))
        self.recurrent = nn.LSTM(channels, config.recurrent_size, num_layers=2, batch_first=True)
        layers: list[nn.Module] = []
        width = config.recurrent_size * (config.history + 1)
        for size in config.dense_sizes:
            layers += [nn.Linear(width, size), nn.ReLU(), nn.Dropout(config.dropout)]
            width = size
        layers.append(nn.Linear(width, config.horizon + 1))
        self.head = nn.Sequential(*layers)
        self.reset()

    # --- the model ----------------------------------------------------------------------------
    def angles_normalized(self, window: torch.Tensor) -> torch.Tensor:
        """(B, history+1, 58) raw tactile -> (B, horizon+1) normalized angles."""
        features, _ = self.recurrent(self.processor.tactile(window))
        return self.head(features.flatten(1))

    def forward(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        target = batch[ANGLE].float().reshape(len(batch[ANGLE]), -1)
        prediction = self.angles_normalized(batch[TACTILE])
        loss = F.mse_loss(prediction, self.processor.angles(target))
        error = (self.processor.degrees(prediction.detach()) - target).abs().mean()
        return {"loss": loss, "mae_deg": error}

    @torch.no_grad()
    def predict(self, observation: dict[str, Any], samples: int = 1) -> Prediction:
        """Angles (deg) for t..t+horizon from a tactile window `(history+1, 58)`: the mean and spread of
        `samples` Monte Carlo dropout passes, run as one batch (deterministic when samples == 1)."""
        window = torch.as_tensor(np.asarray(observation[TACTILE]), dtype=torch.float32)
        expected = (self.config.history + 1, *self.config.feature_shapes[TACTILE])
        if tuple(window.shape) != expected:
            raise ValueError(f"predict needs a tactile window of shape {expected}, got {tuple(window.shape)}")
        self.eval()
        self.head.train(samples > 1)  # dropout on only when sampling
        draws = self.processor.degrees(self.angles_normalized(window[None].expand(max(samples, 1), -1, -1)))
        self.head.eval()
        std = draws.std(0) if samples > 1 else torch.zeros_like(draws[0])
        return Prediction(mean=draws.mean(0), std=std, samples=draws)

    # --- the controller (eq. 2.3) -----------------------------------------------------------
    def reset(self) -> None:
        self._window: deque[np.ndarray] = deque(maxlen=self.config.history + 1)
        self._estimates: deque[float] = deque(maxlen=self.config.velocity_steps + 1)  # predicted[0]s
        self._confirmed = 0
        self._closed = False
        self.last_prediction: np.ndarray | None = None
        self.last_reading: dict[str, float] | None = None  # velocity and pad force read with it

    def velocity(self, predicted: np.ndarray) -> float:
        """The object's angular velocity (deg/s, >= 0): over the forecast's first `velocity_steps`
        steps, or ("measured") over the current-angle estimates of the last ones `select_action`
        made (fewer at a rollout's start; 0 before the second)."""
        if self.config.velocity_source == "measured":
            if len(self._estimates) < 2:
                return 0.0
            change, steps = self._estimates[-1] - self._estimates[0], len(self._estimates) - 1
        else:
            steps = self.config.velocity_steps
            change = float(predicted[steps] - predicted[0])
        return max(0.0, change / (steps * STEP_SECONDS))

    def run_on(self, velocity: float, pad_force: float = REFERENCE_FORCE) -> float:
        """How far (deg) the object turns on after a close at `velocity` (deg/s) with `pad_force` (N,
        both pads) on it: `run_on` * (v / 200)^velocity exponent * (force / 10)^force exponent."""
        config = self.config
        if config.run_on <= 0 or velocity <= 0:
            return 0.0
        return (
            config.run_on
            * (velocity / REFERENCE_SPEED) ** config.run_on_velocity_exponent
            * (max(pad_force, MIN_PAD_FORCE) / REFERENCE_FORCE) ** config.run_on_force_exponent
        )

    def stopping_angle(self, predicted: np.ndarray, pad_force: float = REFERENCE_FORCE) -> float:
        """Where the object would come to rest if the gripper closed now: the angle predicted
        `lookahead` steps ahead plus its run-on at its angular velocity (`velocity`) and this total
        `pad_force` (N)."""
        return float(predicted[self.config.lookahead]) + self.run_on(self.velocity(predicted), pad_force)

    @torch.no_grad()
    def select_action(self, observation: dict[str, Any]) -> np.ndarray:
        """Keep the loosened grip (`grip.loosened`) until the predicted stopping angle reaches the
        target (`goal.angle`), then close (255) and stay closed."""
        if "grip.loosened" not in observation:
            raise KeyError("the dpm controller needs observation['grip.loosened'] (the slip env gives it)")
        self._window.append(np.asarray(observation[TACTILE], dtype=np.float32))
        target = float(observation.get("goal.angle", self.config.target_angle))
        if not self._closed and len(self._window) == self._window.maxlen:
            self.last_prediction = self.predict({TACTILE: np.stack(self._window)}).mean.numpy()
            self._estimates.append(float(self.last_prediction[0]))
            self.last_reading = {
                "velocity": self.velocity(self.last_prediction),
                "pad_force": float(self._window[-1][: PADS * TAXELS].sum()),
            }
            stopping = self.stopping_angle(self.last_prediction, self.last_reading["pad_force"])
            if self._confirmed < self.config.confirm_steps:  # the grasp is validated first
                self._confirmed = self._confirmed + 1 if stopping < target else 0
            elif stopping >= target:
                self._closed = True
        return np.array([CLOSE if self._closed else float(observation["grip.loosened"])], dtype=np.float32)

    @classmethod
    def tunes(cls, config: DPMConfig) -> bool:
        return config.tune_trials > 0

    @classmethod
    def tune_fields(cls) -> tuple[str, ...]:
        return ("tune_trials", "tune_velocity_sources")

    def tune(self, run: Path, train_episodes: list[dict], progress: bool = True) -> None:
        """Fit the run-on law to the closes of rollouts in the training split's conditions (each
        object, static or dynamic as recorded; tuning seeds), once per velocity source; keep the
        fitted law, or none, whichever stops the objects nearer the target in rollouts there
        (`controller_search`). Writes the choice to the run's config, every fit and candidate to its
        metrics (split "controller")."""
        from mmhub.runs import log_metrics

        from .controller_search import TARGET_KEY, closes, fit_run_on, search

        if not self.tunes(self.config):
            return
        recorded = {
            (int(e["object"]), bool(e.get("dynamic", False))) for e in train_episodes if "object" in e
        }
        if not recorded:
            raise ValueError(f"{run}: the training episodes name no slip object to tune the controller on")
        conditions = [{"object": obj, "dynamic": dynamic} for obj, dynamic in sorted(recorded)]
        trials, target = self.config.tune_trials, self.config.target_angle
        candidates = [{"run_on": "0", "velocity_source": self.config.velocity_source}]
        for source in self.config.tune_velocity_sources:
            points = closes(run, conditions, trials, target, {"velocity_source": source}, progress=progress)
            law = fit_run_on(points, self.config.run_on_velocity_exponent, self.config.run_on_force_exponent)
            log_metrics(
                run, {"split": "controller", "fit": True, "velocity_source": source, **law, "points": points}
            )
            if law["closes"]:  # no close held: nothing measured, no candidate
                candidates.append(
                    {
                        "run_on": f"{law['run_on']:.4g}",
                        "run_on_force_exponent": f"{law['run_on_force_exponent']:.4g}",
                        "velocity_source": source,
                    }
                )
        best, curve = search(run, candidates, conditions, trials, target, progress=progress)
        for i, outcome in enumerate(curve):
            log_metrics(
                run, {"split": "controller", "conditions": conditions, "chosen": i == best, **outcome}
            )
        chosen = {k: float(v) for k, v in curve[best].items() if k.startswith("run_on")}
        self.config = dataclasses.replace(
            self.config, velocity_source=curve[best]["velocity_source"], **chosen
        )
        self.save_pretrained(run)
        if progress:
            print(
                f"controller: run-on {self.config.run_on:.2f} deg at {REFERENCE_SPEED:g} deg/s and "
                f"{REFERENCE_FORCE:g} N, force exponent {self.config.run_on_force_exponent:.2f}, "
                f"{self.config.velocity_source} velocity ({TARGET_KEY} {curve[best][TARGET_KEY]:.1f} "
                f"over {conditions}, tuning seeds)"
            )

    # --- data: slip samples only, balanced over angles ----------------------------------------
    def select_samples(self, dataset, split: str):
        """Drop samples whose current angle is below `min_angle`, then cap the samples per degree
        at the count of the rarest degree in `balance_range` (the research's balancing)."""
        angle = dataset.current_values(ANGLE).reshape(-1).numpy()
        keep = np.flatnonzero(angle >= self.config.min_angle)
        if self.config.balance and len(keep):
            lo, hi = self.config.balance_range
            degree = np.floor(angle[keep]).astype(int)
            counts = np.bincount(degree, minlength=int(hi) + 1)[int(lo) : int(hi) + 1]
            cap = int(counts[counts > 0].min()) if (counts > 0).any() else 0
            rng = np.random.default_rng([self.config.seed, sum(map(ord, split))])
            chosen = []
            for d in np.unique(degree):
                rows = keep[degree == d]
                chosen.append(rng.choice(rows, size=min(cap, len(rows)), replace=False) if cap else rows)
            keep = np.sort(np.concatenate(chosen))
        return dataset.subset(torch.as_tensor(keep, dtype=torch.long))

    # --- offline evaluation ---------------------------------------------------------------------
    @torch.no_grad()
    def predict_dataset(self, dataset) -> tuple[np.ndarray, np.ndarray]:
        """Deterministic predictions and true angles (deg) for every sample: (N, horizon+1) each."""
        self.eval()
        predictions, truths = [], []
        for batch in iterate_batches(dataset, 1024, shuffle=False, seed=0):
            predictions.append(self.processor.degrees(self.angles_normalized(batch[TACTILE])).numpy())
            truths.append(batch[ANGLE].reshape(len(batch[ANGLE]), -1).numpy())
        if not predictions:
            raise ValueError("no held-out slip samples (angles >= min_angle) to evaluate on")
        return np.concatenate(predictions), np.concatenate(truths)

    def errors_by_target(
        self, predicted: np.ndarray, true: np.ndarray, width: float = 1.0
    ) -> dict[float, np.ndarray]:
        """Prediction errors (deg) at every predicted step whose true angle is within `width` of each
        target angle, over all steps t..t+horizon (the research's Figure 2.8)."""
        return {t: (predicted - true)[np.abs(true - t) < width] for t in self.config.eval_targets}

    def mc_spread_by_target(
        self, dataset, true: np.ndarray, per_target: int = 5, width: float = 1.0
    ) -> dict[float, np.ndarray]:
        """Monte Carlo dropout errors at the lookahead step: for up to `per_target` samples whose true
        angle there (`true`, from `predict_dataset`) is the target, `mc_samples` stochastic passes
        each (Figures 2.6-2.7)."""
        rng = np.random.default_rng(self.config.seed)
        spread = {}
        for t in self.config.eval_targets:
            rows = np.flatnonzero(np.abs(true[:, self.config.lookahead] - t) < width)
            errors = []
            for row in rng.choice(rows, size=min(per_target, len(rows)), replace=False):
                window = dataset.get_batch(torch.as_tensor([int(row)]))[TACTILE][0]
                draws = self.predict({TACTILE: window.numpy()}, samples=self.config.mc_samples).samples
                errors.append(draws[:, self.config.lookahead].numpy() - true[row, self.config.lookahead])
            spread[t] = np.concatenate(errors) if errors else np.zeros(0)
        return spread

    def evaluate_offline(self, dataset) -> dict[str, float]:
        predicted, true = self.predict_dataset(dataset)
        error = predicted - true
        metrics = {
            "samples": int(len(true)),
            "mae_deg": float(np.abs(error).mean()),
            "rmse_deg": float(np.sqrt((error**2).mean())),
            f"mae_deg_at_lookahead_{self.config.lookahead}": float(
                np.abs(error[:, self.config.lookahead]).mean()
            ),
        }
        for t, e in self.errors_by_target(predicted, true).items():
            if len(e):
                metrics[f"median_abs_error_deg_at_{t:.0f}"] = float(np.median(np.abs(e)))
        return metrics

    def report_offline(self, dataset, report, out: Path) -> None:
        """Box plots of the prediction error per target angle and the Monte Carlo spread per target."""
        import matplotlib.pyplot as plt

        from mmhub.reports import Table

        predicted, true = self.predict_dataset(dataset)
        errors = self.errors_by_target(predicted, true)
        spread = self.mc_spread_by_target(dataset, true)
        targets = self.config.eval_targets
        rows = []
        for t in targets:
            e, s = errors[t], spread[t]
            q1, median, q3 = np.percentile(e, [25, 50, 75]) if len(e) else (np.nan,) * 3
            rows.append([f"{t:.0f}", len(e), median, q3 - q1, float(s.std()) if len(s) else np.nan, len(s)])
        report.tables.append(
            Table(
                "Prediction error per target angle (all predicted steps) and Monte Carlo dropout spread "
                f"({self.config.mc_samples} passes per sample, step {self.config.lookahead})",
                [
                    "target (deg)",
                    "predicted steps",
                    "median error (deg)",
                    "IQR (deg)",
                    "MC std (deg)",
                    "MC draws",
                ],
                rows,
            )
        )
        figure, axis = plt.subplots(figsize=(7, 3.8))
        present = [t for t in targets if len(errors[t])]
        axis.boxplot([errors[t] for t in present], showfliers=False)
        axis.set_xticks(range(1, len(present) + 1), [f"{t:.0f}" for t in present])
        axis.axhline(0, color="grey", lw=0.8)
        axis.set_xlabel("target angle (deg)")
        axis.set_ylabel("predicted - true (deg)")
        report.add_figure(
            out, "error_by_target.png", "Prediction error per target angle (test split)", figure
        )
        figure, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8))
        grid = np.linspace(-40, 40, 400)
        for t in targets:
            if len(spread[t]) > 1:  # a Gaussian per target with the mean set to zero, as Figure 2.7
                sigma = max(float(spread[t].std()), 1e-3)
                left.plot(
                    grid, np.exp(-0.5 * (grid / sigma) ** 2) / (sigma * np.sqrt(2 * np.pi)), label=f"{t:.0f}"
                )
        left.set_xlabel("deviation from the mean prediction (deg)")
        left.set_ylabel("density")
        left.legend(title="target", fontsize=7)
        middle = min(targets, key=lambda t: abs(t - 90))
        if len(spread[middle]):
            right.hist(spread[middle], bins=40, color="tab:blue")
        right.set_xlabel(f"predicted - true at step {self.config.lookahead} (deg), target {middle:.0f}")
        right.set_ylabel("passes")
        report.add_figure(out, "mc_spread.png", "Monte Carlo dropout spread per target angle", figure)
