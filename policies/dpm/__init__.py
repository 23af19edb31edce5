"""Deep predictive model (DPM) for active slip control: tactile windows -> the object's next angles."""

from .modeling_dpm import DPMPolicy  # noqa: F401  (registers "dpm")
