"""Old import paths of names that moved: each keeps working for one release, with a warning.

A module that lost names sets ``__getattr__ = moved(__name__, {...})`` (or
:func:`moved_module` for a module that moved whole, :func:`renamed` for names that changed);
reading an old name imports its new home on first use and warns with a ``DeprecationWarning``
that names the new path. The table of every old path is in CHANGELOG.md.
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["moved", "moved_module", "renamed"]


def _warn(old: str, new: str, stacklevel: int = 3, verb: str = "moved to") -> None:
    warnings.warn(
        f"{old} {verb} {new}; import it from there (the old path is removed in the next release).",
        DeprecationWarning,
        stacklevel=stacklevel,
    )


def _redirect(old_module: str, paths: Mapping[str, str], verb: str) -> Callable[[str], Any]:
    """A module ``__getattr__``: each old name of ``paths`` reads the object at its full path
    (``"package.module.Name"``) and warns that it ``verb`` that path."""

    def __getattr__(name: str) -> Any:
        new = paths.get(name)
        if new is None:
            raise AttributeError(f"module {old_module!r} has no attribute {name!r}")
        module, _, new_name = new.rpartition(".")
        _warn(f"{old_module}.{name}", new, verb=verb)
        return getattr(importlib.import_module(module), new_name)

    return __getattr__


def moved(old_module: str, names: Mapping[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``old_module``: ``names`` maps each moved name to the
    module that now holds it (same name)."""
    return _redirect(old_module, {n: f"{m}.{n}" for n, m in names.items()}, "moved to")


def moved_module(old_module: str, new_module: str) -> Callable[[str], Any]:
    """A module ``__getattr__`` for a module that moved whole to ``new_module``: every public
    name of the new module (its ``__all__``) is read through the old path, with a warning."""

    def __getattr__(name: str) -> Any:
        new = importlib.import_module(new_module)
        if name.startswith("_") or not hasattr(new, name):
            raise AttributeError(f"module {old_module!r} has no attribute {name!r}")
        _warn(f"{old_module}.{name}", f"{new_module}.{name}")
        return getattr(new, name)

    return __getattr__


def renamed(old_module: str, names: Mapping[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``old_module``: ``names`` maps each old name to the full
    path of the name that replaced it (``"package.module.NewName"``)."""
    return _redirect(old_module, names, "was renamed")
