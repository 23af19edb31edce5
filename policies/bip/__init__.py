from . import modeling_bip  # noqa: F401  (registers the family)
from .configuration_bip import BIPConfig
from .modeling_bip import BIPPolicy

__all__ = ["BIPConfig", "BIPPolicy"]
