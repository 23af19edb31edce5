"""Task suites; importing this package registers every suite in `mmhub.registry.SUITES`."""

from __future__ import annotations

from typing import Any

from mmhub.registry import SUITES
from mmhub.suite import Suite, SuiteEnv

from . import mountaincar  # noqa: F401  (registers the suite)


def get_suite(name: str) -> Suite:
    return SUITES.get(name)()


def make_env(name: str, render: bool = False, **options: Any) -> SuiteEnv:
    return get_suite(name).make_env(render=render, **options)
