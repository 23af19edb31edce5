from . import modeling_promp  # noqa: F401  (registers the family)
from .configuration_promp import ProMPConfig
from .modeling_promp import ProMPPolicy

__all__ = ["ProMPConfig", "ProMPPolicy"]
