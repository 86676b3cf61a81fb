"""Public names that load their module on first use, so a package's import stays light."""

from __future__ import annotations

import importlib


def lazy_exports(package: str, where: dict[str, str], namespace: dict):
    """``__getattr__`` and ``__dir__`` for a package whose public names live in submodules.

    ``where`` maps each public name to the module defining it (relative to ``package``);
    once loaded, a name becomes a plain attribute of ``namespace`` (the package's globals).
    """

    def __getattr__(name: str):
        if name in where:
            value = getattr(importlib.import_module(where[name], package), name)
            namespace[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(namespace.get("__all__", ())) | set(where))

    return __getattr__, __dir__
