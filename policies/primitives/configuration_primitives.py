"""What BIP and ProMP share in their configs: the basis representation, what is observed, how
commands are read; every hyper-parameter with its default and a one-line reason."""

from __future__ import annotations

from dataclasses import dataclass, field

from mmhub.policy import PolicyConfig


def insertion_modalities() -> dict[str, dict]:
    """The research's basis per modality; `command` is what the arms are sent (controlled)."""
    return {
        "joints": {
            "feature": "observation.joints",
            "dims": [0, 12],
            "basis": "gaussian",
            "size": 5,
            "width": 0.1,
        },
        "tcp": {"feature": "observation.tcp", "dims": [0, 14], "basis": "gaussian", "size": 7, "width": 0.2},
        "object": {
            "feature": "observation.environment_state",
            "dims": [0, 7],
            "basis": "sigmoidal",
            "size": 11,
            "width": 0.15,
        },
        "wrench": {"feature": "observation.wrench", "dims": [0, 12], "basis": "polynomial", "size": 5},
        "command": {"feature": "action", "dims": [0, 12], "basis": "gaussian", "size": 5, "width": 0.1},
    }


@dataclass
class PrimitiveConfig(PolicyConfig):
    """What BIP and ProMP share: the representation, what is observed, how commands are read."""

    input_features: list[str] = field(
        default_factory=lambda: [
            "observation.joints",
            "observation.tcp",
            "observation.environment_state",
            "observation.wrench",
        ]
    )
    closed_form: bool = True  # fitted from the demonstrations in one pass
    split: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0])  # every demo is a member
    modalities: dict[str, dict] = field(default_factory=insertion_modalities)
    observed: list[str] = field(
        default_factory=lambda: ["joints", "tcp", "object", "wrench"]
    )  # drop "wrench": no F/T
    controlled: str = "command"
    # modalities zeroed on an episode's first reading, as the recording zeroed them (the F/T sensors
    # once the bracket hangs from them): a constant bias of this run's sensors is re-tared away
    tare: list[str] = field(default_factory=lambda: ["wrench"])
    action_size: int = 14  # the command dims, then one gripper command per arm
    lookahead_steps: float = 2.0  # commands are read this many (estimated) steps ahead of the phase
    release_phase: float = 0.96  # grippers open once the estimated phase passes this (research)
    # R is the basis-fit residual variance times this: the fit error alone underestimates how far a
    # run departs from the demonstrations (8 varied starts, 17 teleop demos: x1 and x10 succeed
    # 4/8, x100 and x1000 8/8)
    noise_scale: float = 100.0
    modality_noise: dict[str, float] = field(default_factory=dict)  # per-modality multipliers instead
    num_demos: int = 0  # set by fit; sizes the saved arrays
    mean_length: float = 0.0  # frames per demonstration, set by fit
