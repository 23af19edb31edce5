"""Policy families; importing this package registers every family in `mmhub.registry.POLICIES`."""

from . import bc, bip, promp  # noqa: F401  (register the families)
