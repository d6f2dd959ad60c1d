r"""What a task family hands the registry: one env and a :class:`TaskFinish`, plus the checks.

A family's ``build_one(**kwargs)`` returns ``(env, TaskFinish(...))`` (or a bare env, read as
``TaskFinish()``); :func:`firl_torchrl.envs.make_env` then validates ``num_envs``, fans out
(a natively batched sim, or a ``SerialEnv`` of finished workers) and finishes every env the
same way (``firl_torchrl.envs.registry``). This module imports nothing of the registry, so
the families (``sloped_gym``, ``dmc``, ``spot``, ``directional``) import it without a circle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["TaskFinish", "check_num_envs", "check_int", "check_noise", "check_distance"]


@dataclass(frozen=True)
class TaskFinish:
    r"""How the registry finishes one env of a task (the transforms it appends, in order).

    1. ``root_body`` set: ``MujocoKinematics(root_body, floor_geom, normal_noise_deg, seed)``
       (the env has MuJoCo state) and ``DoubleToFloat``; unset: the env writes the
       ``("physics", ...)`` keys itself (``DirectionalTerrain``);
    2. ``cat_keys``: ``CatTensors(cat_keys, "observation")`` (dm_control's split observation);
    3. ``StepCounter(max_episode_steps)`` (``"step_count"``; ``None``: count only, the env
       truncates itself);
    4. ``TaskProgress(forward, target_distance)`` (``("task", "distance")`` along ``forward``
       since the reset; with ``target_distance=None`` the env writes its own
       ``("task", "success")`` / ``("task", "fall")`` and only the distance is added).

    Args:
        forward: ``[3]`` direction of the task's progress (world frame, normalised).
        max_episode_steps: horizon of the ``StepCounter`` (``None``: no truncation by it).
        target_distance: success distance along ``forward`` (m), or ``None`` (see above).
        root_body: the body whose position and velocity ``MujocoKinematics`` reads.
        floor_geom: the geom whose normal is the terrain normal.
        cat_keys: observation entries concatenated into ``"observation"``.

    Examples:
        >>> from firl_torchrl.envs.task import TaskFinish
        >>> TaskFinish(forward=(1.0, 0.0, 0.0), max_episode_steps=200).target_distance is None
        True
    """

    forward: Sequence[float] = (1.0, 0.0, 0.0)
    max_episode_steps: int | None = None
    target_distance: float | None = None
    root_body: str | None = None
    floor_geom: str = "floor"
    cat_keys: tuple | None = None


def check_num_envs(num_envs: Any) -> int | None:
    """The one ``num_envs`` rule: ``None`` (one unbatched env, batch ``[]``) or an int >= 1.

    Examples:
        >>> from firl_torchrl.envs.task import check_num_envs
        >>> check_num_envs(None), check_num_envs(4)
        (None, 4)
    """
    if num_envs is None:
        return None
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(
            f"num_envs must be None (one unbatched env) or an int >= 1, got num_envs={num_envs!r}"
        )
    return int(num_envs)


def check_int(name: str, value: Any, minimum: int = 1) -> int:
    """``value`` as an int ``>= minimum``, or a ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {name}={value!r}")
    return int(value)


def check_noise(value: Any) -> float:
    """``normal_noise_deg`` as a finite non-negative float, or a ``ValueError`` naming it."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ValueError(
            f"normal_noise_deg must be a finite non-negative angle in degrees, got {value!r}"
        )
    return float(value)


def check_distance(value: Any) -> float:
    """``target_distance`` as a positive float (m), or a ``ValueError`` naming it."""
    if isinstance(value, bool) or not (
        isinstance(value, (int, float)) and math.isfinite(value) and value > 0
    ):
        raise ValueError(f"target_distance must be a positive distance in metres, got {value!r}")
    return float(value)
