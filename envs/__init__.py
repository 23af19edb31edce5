"""Task suites; importing this package registers every suite in `mmhub.registry.SUITES`."""

from __future__ import annotations

import os
from typing import Any

# offscreen rendering; mujoco picks its GL backend when first imported, so this must come first
os.environ.setdefault("MUJOCO_GL", "egl")

from mmhub.registry import SUITES
from mmhub.suite import Suite, SuiteEnv

from . import insertion, mountaincar, slip  # noqa: F401  (register the suites)


def get_suite(name: str) -> Suite:
    return SUITES.get(name)()


def make_env(name: str, render: bool = False, **options: Any) -> SuiteEnv:
    return get_suite(name).make_env(render=render, **options)
