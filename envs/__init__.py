"""Task suites, one package each (`envs/<suite>/`), plus `envs/common/` for the dual-UR5e world.

Layout of a suite package: `suite.py` declares the schema, the typed options and the `Suite`
entry points and imports no simulator; `env.py` is the environment and the recorded
demonstration; `world.py`/`scene.py`/`expert.py`/assets are the simulation behind it. Suites are
declared here by name and module path and imported only when used.
"""

from __future__ import annotations

import os
from typing import Any

# offscreen rendering; mujoco picks its GL backend when first imported, so this must come first
os.environ.setdefault("MUJOCO_GL", "egl")

from mmhub.registry import SUITES  # noqa: E402
from mmhub.suite import Suite, SuiteEnv  # noqa: E402

SUITES.declare("describe", "mmhub.envs.describe.suite:DescribeSuite")
SUITES.declare("insertion", "mmhub.envs.insertion.suite:InsertionSuite")
SUITES.declare("mountaincar", "mmhub.envs.mountaincar.suite:MountainCarSuite")
SUITES.declare("slip", "mmhub.envs.slip.suite:SlipSuite")
SUITES.declare("tabletop", "mmhub.envs.tabletop.suite:TabletopSuite")


def get_suite(name: str) -> Suite:
    return SUITES.get(name)()


def make_env(name: str, render: bool = False, **options: Any) -> SuiteEnv:
    return get_suite(name).make_env(render=render, **options)
