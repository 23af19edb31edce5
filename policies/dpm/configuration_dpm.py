"""DPM hyper-parameters, each with its default and the reason for it (research chapter 2)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from mmhub.policy import PolicyConfig, config_field, one_of

TACTILE, ANGLE = "observation.tactile", "annotation.object_angle"
STEP_SECONDS = 0.01  # one predicted step: the slip suite's 100 Hz
REFERENCE_FORCE = 10.0  # N on both pads together, where `run_on` holds as set
REFERENCE_SPEED = 200.0  # deg/s, where `run_on` holds as set
MIN_PAD_FORCE = 0.1  # N: the run-on law reads a lighter squeeze (an open pad) as this
# where the controller's angular velocity comes from: the forecast's first `velocity_steps` steps,
# or the change of the model's current-angle estimate over the last `velocity_steps` steps
VELOCITY_SOURCES = ("forecast", "measured")


@dataclass
class DPMConfig(PolicyConfig):
    type: ClassVar[str] = "dpm"
    input_features: list[str] = field(default_factory=lambda: [TACTILE])  # 56 static + 2 dynamic
    output_features: list[str] = field(default_factory=lambda: [ANGLE])
    history: int = 5  # tactile frames before the current one: the window t-5..t
    # "per_pad": each pad's taxels divided by its total force (processor_dpm.per_pad); "dataset":
    # every channel standardized by the dataset's statistics (the research). Trained on objects 1
    # and 2 (README's commands), the dataset-standardized model predicted the unseen soft objects
    # 25 degrees ahead at 60-100 degrees and stopped them 13-14 short of 90; per_pad 3 ahead, 3-4
    # short (README: the slip numbers)
    tactile_input: str = config_field("per_pad", check=one_of(("dataset", "per_pad")))
    horizon: int = 20  # predicted angles t..t+20 (one step = 10 ms at 100 Hz)
    recurrent_size: int = 64  # two recurrent (LSTM) layers of this width
    dense_sizes: list[int] = field(default_factory=lambda: [128, 64])  # then the output layer: 3 dense
    dropout: float = 0.2  # between the dense layers; kept on for Monte Carlo dropout
    min_angle: float = 13.0  # angles below this are the 10-degree slope, not slip: dropped
    balance_range: list[float] = field(default_factory=lambda: [13.0, 175.0])  # degrees balanced
    balance: bool = True  # cap samples per degree at the rarest degree's count
    split: list[float] = field(default_factory=lambda: [0.7, 0.2, 0.1])  # by episode
    pad_windows: bool = False  # no example crosses an episode boundary
    steps: int = 4000
    batch_size: int = 256
    lr: float = 1e-3  # Adam (AdamW without weight decay), as the research
    weight_decay: float = 0.0
    eval_every: int = 250
    mc_samples: int = 500  # stochastic forward passes for the uncertainty analysis
    target_angle: float = 90.0  # the controller's default target (the env's goal overrides it)
    # which predicted step the controller compares with the target: the research used 19 for its
    # robot's latency; here the gripper acts within a 10 ms step, and scripts/eval_slip.py's search
    # (training objects, tuning seeds) found 0 best (README: the slip numbers)
    lookahead: int = 0
    # after the close the object turns on while the squeeze rises with the gripper's lag: the
    # braking torque grows from zero, so an object at v deg/s stops after about v^1.5 (a constant
    # braking would give v^2: fitted freely on the README's data the exponent came out 1.53, and the
    # v^2 law read the soft unseen objects' run-on twice too long). A firmer squeeze belongs to a
    # heavier object, which turns on further. So the controller closes once the predicted angle plus
    # run_on * (v / 200 deg/s)^run_on_velocity_exponent * (pad force / 10 N)^run_on_force_exponent
    # reaches the target; run_on 0 = not modelled. v comes from `velocity_source` over
    # `velocity_steps`. `mmhub train dpm` fits run_on and the force exponent to the closes of its
    # own rollouts; the defaults are that fit on the README's data, rounded (README: the slip numbers)
    run_on: float = config_field(3.8, minimum=0)  # deg at 200 deg/s with 10 N on the pads
    run_on_velocity_exponent: float = config_field(1.5, minimum=0)
    run_on_force_exponent: float = config_field(0.5)
    velocity_steps: int = config_field(5, minimum=1)
    # the forecast's velocity, or the change of the model's own current-angle estimates (which lags
    # by `velocity_steps`); the fit runs for each source `tune_velocity_sources` names
    velocity_source: str = config_field("forecast", check=one_of(VELOCITY_SOURCES))
    # after training: `tune_trials` rollouts to `target_angle` per training condition (the objects
    # of the training split, static or dynamic as recorded) on tuning seeds, with the run-on law as
    # configured; run_on and its force exponent are fitted (least squares in logs) to the run-on
    # each close measured against what the controller read then (velocity, pad force). The fitted
    # law of each velocity source and no run-on model then run `tune_trials` rollouts per condition
    # again, and the least mean |offset| is written to the run's config, every candidate and fit
    # to its metrics. 0 keeps the settings as set. Resumable: `train --resume --set tune_...`
    # fits the trained model again
    tune_trials: int = config_field(5, minimum=0, resumable=True)
    tune_velocity_sources: list[str] = config_field(
        factory=lambda: ["forecast"],
        resumable=True,
        check=lambda v: (
            None
            if v and set(v) <= set(VELOCITY_SOURCES)
            else f"must list some of {', '.join(VELOCITY_SOURCES)}, got {v!r}"
        ),
    )
    confirm_steps: int = 5  # grasp validated: predictions below the target for this many steps
    eval_targets: list[float] = field(default_factory=lambda: [20.0 * i for i in range(1, 9)])  # 20..160

    def windows(self) -> dict[str, list[int]]:
        return {
            TACTILE: list(range(-self.history, 1)),
            ANGLE: list(range(0, self.horizon + 1)),
        }
