"""firl-torchrl: Finsler Reinforcement Learning components for TorchRL.

A direction-dependent Finsler cost ``F(x, v)`` as a TorchRL transform, dynamic CVaR
optimisation with a distributional critic, sloped locomotion tasks and their evaluation.

Examples:
    >>> import firl_torchrl as firl
    >>> t = firl.FinslerTransform()
    >>> t.out_keys
    ['finsler_cost']
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# every submodule loads on first use (``firl.geometry``, ``import firl_torchrl.risk``): the
# ``firl`` command's help imports this package without torch
_LAZY_SUBMODULES = (
    "envs",
    "evaluation",
    "exact",
    "geometry",
    "keys",
    "modules",
    "objectives",
    "recipes",
    "risk",
    "transforms",
)

__all__ = [
    "FinslerTransform",
    "MujocoKinematics",
    *_LAZY_SUBMODULES,
]


_LAZY_ATTRS = {
    "FinslerTransform": "firl_torchrl.transforms",
    "MujocoKinematics": "firl_torchrl.transforms",
}


def __getattr__(name: str) -> Any:
    # everything loads on first use: the pure math (geometry, risk) imports without TorchRL's
    # env stack, and ``firl --help`` without torch
    if name in _LAZY_ATTRS:
        return getattr(importlib.import_module(_LAZY_ATTRS[name]), name)
    if name in _LAZY_SUBMODULES:
        return importlib.import_module(f"firl_torchrl.{name}")
    raise AttributeError(f"module 'firl_torchrl' has no attribute {name!r}")


def __dir__() -> list[str]:
    # the lazy names too (``dir(firl)``, tab completion), without loading them
    return sorted({"__version__", *__all__})
