"""Policy families; importing this package registers every family in `mmhub.registry.POLICIES`."""

from . import bc  # noqa: F401  (registers the family)
