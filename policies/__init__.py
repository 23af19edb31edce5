"""Policy families; importing this package registers every family in `mmhub.registry.POLICIES`."""

from . import bc, bip, dpm, promp  # noqa: F401  (register the families)
