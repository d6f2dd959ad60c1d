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

from firl_torchrl import geometry, keys, risk

__version__ = "0.1.0"

_LAZY_SUBMODULES = ("envs", "evaluation", "modules", "objectives", "recipes", "transforms")

__all__ = [
    "FinslerTransform",
    "MujocoKinematics",
    "geometry",
    "keys",
    "risk",
    *_LAZY_SUBMODULES,
]


_LAZY_ATTRS = {
    "FinslerTransform": "firl_torchrl.transforms",
    "MujocoKinematics": "firl_torchrl.transforms",
}


def __getattr__(name: str) -> Any:
    # TorchRL-facing pieces load on first use, so the pure math (geometry, risk) imports
    # without TorchRL's env stack.
    if name in _LAZY_ATTRS:
        return getattr(importlib.import_module(_LAZY_ATTRS[name]), name)
    if name in _LAZY_SUBMODULES:
        return importlib.import_module(f"firl_torchrl.{name}")
    raise AttributeError(f"module 'firl_torchrl' has no attribute {name!r}")
