"""Registries by name: suites and policy families are declared by name and module path, and a
module is imported only when its entry is used (LeRobot's habit: listing, inspecting and
validating never loads a simulator or a model).

The core never names a suite or family: `mmhub.envs` and `mmhub.policies` declare theirs in their
package `__init__`, which imports nothing heavy; a registry imports that package on first use.
"""

from __future__ import annotations

import importlib
from typing import Any, Generic, TypeVar

from mmhub.errors import UnknownNameError  # noqa: F401  (re-exported)

T = TypeVar("T")


class Registry(Generic[T]):
    def __init__(self, kind: str, plugin_package: str) -> None:
        self.kind = kind
        self._plugin_package = plugin_package
        self._targets: dict[str, str] = {}  # name -> "package.module:Attribute"
        self._loaded: dict[str, T] = {}
        self._declared = False

    def declare(self, name: str, target: str) -> None:
        """Register `name` as the object `module.path:Attribute`, imported on first `get`."""
        module, sep, attribute = target.partition(":")
        if not sep or not module or not attribute:
            raise ValueError(f"{self.kind} {name!r}: target must be 'module.path:Attribute', got {target!r}")
        if self._targets.get(name, target) != target:
            raise ValueError(f"{self.kind} {name!r} is declared twice ({self._targets[name]}, {target})")
        self._targets[name] = target

    def _declare_plugins(self) -> None:
        if not self._declared:
            self._declared = True
            importlib.import_module(self._plugin_package)

    def module_path(self, name: str) -> str:
        """The module that defines `name` (without importing it)."""
        return self._target(name).partition(":")[0]

    def _target(self, name: str) -> str:
        self._declare_plugins()
        if name not in self._targets:
            known = ", ".join(sorted(self._targets)) or "none"
            raise UnknownNameError(f"unknown {self.kind} {name!r}; known: {known}")
        return self._targets[name]

    def get(self, name: str) -> T:
        if name not in self._loaded:
            module, _, attribute = self._target(name).partition(":")
            entry: Any = getattr(importlib.import_module(module), attribute)
            self._loaded[name] = entry
        return self._loaded[name]

    def names(self) -> list[str]:
        self._declare_plugins()
        return sorted(self._targets)


SUITES: Registry = Registry("suite", "mmhub.envs")
POLICIES: Registry = Registry("policy family", "mmhub.policies")
