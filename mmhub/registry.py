"""Registries by name: suites and policy families register themselves; the core looks them up.

The core never imports `mmhub.envs` or `mmhub.policies` at module level; `load_plugins` imports
them on first lookup so their registration code runs.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class UnknownNameError(KeyError):
    def __str__(self) -> str:  # KeyError quotes its message; a user should read it plainly
        return str(self.args[0])


class Registry(Generic[T]):
    def __init__(self, kind: str, plugin_package: str) -> None:
        self.kind = kind
        self._plugin_package = plugin_package
        self._entries: dict[str, T] = {}
        self._loaded = False

    def register(self, name: str) -> Callable[[T], T]:
        def decorator(entry: T) -> T:
            if name in self._entries and self._entries[name] is not entry:
                raise ValueError(f"{self.kind} {name!r} is registered twice")
            self._entries[name] = entry
            return entry

        return decorator

    def _load_plugins(self) -> None:
        if not self._loaded:
            self._loaded = True
            importlib.import_module(self._plugin_package)

    def get(self, name: str) -> T:
        self._load_plugins()
        if name not in self._entries:
            known = ", ".join(sorted(self._entries)) or "none"
            raise UnknownNameError(f"unknown {self.kind} {name!r}; known: {known}")
        return self._entries[name]

    def names(self) -> list[str]:
        self._load_plugins()
        return sorted(self._entries)


SUITES: Registry = Registry("suite", "mmhub.envs")
POLICIES: Registry = Registry("policy family", "mmhub.policies")
