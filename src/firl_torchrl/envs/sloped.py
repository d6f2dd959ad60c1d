r"""MjSpec builders for sloped planar walkers (Hopper, Walker2d, HalfCheetah).

A slope of ``theta`` degrees is a floor turned about the world ``y`` axis so that the robot's
forward direction ``+x`` goes **uphill** when ``theta > 0`` (``theta < 0``: downhill, ``0``:
the stock flat scene). With

.. math::

    t = (\cos\theta, 0, \sin\theta), \qquad n = (-\sin\theta, 0, \cos\theta)

(``t`` the uphill along-slope direction, ``n`` the floor normal), the builder

* turns the floor plane so that its normal is ``n`` (gravity stays ``(0, 0, -g)``);
* turns the root slide joints: ``rootx`` slides along ``t`` and ``rootz`` along ``n``, so
  ``qpos[0]`` is the distance along the slope and ``qpos[1]`` the height above the tilted floor
  (for Hopper/Walker2d, whose ``rootz`` has ``ref = 1.25``); the stock healthy checks
  (``qpos[1]`` = height, ``qpos[2]`` = torso pitch against gravity) and the forward reward
  (``d qpos[0] / dt``) therefore keep their meaning;
* leaves the torso frame upright with respect to gravity (a robot balancing on a slope stands
  upright, not normal to the floor: tilting gravity instead breaks Hopper's angle check at 12
  degrees, shared/DESIGN.md);
* moves the torso along ``n`` so that the robot's lowest point has the same clearance above
  the tilted floor as in the stock flat model (the feet start on the slope, not in it or
  floating above it).

The stock XML files are gymnasium's own (``gymnasium/envs/mujoco/assets``); the generated MJCF
is written once per (robot, angle) to a cache folder and passed to gymnasium as ``xml_file=``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import warnings
from contextlib import contextmanager
from functools import cache, lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import mujoco
import numpy as np


@contextmanager
def quiet_compile():
    """Silence mujoco 4's deprecation warning for ``<compiler settotalmass=...>``.

    gymnasium's and dm_control's cheetah XML use it; the models are theirs, so they are kept
    as they are and only that one warning is filtered while compiling.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="compiler attribute 'settotalmass'")
        yield


__all__ = [
    "SLOPED_ROBOTS",
    "task_data",
    "slope_axes",
    "floor_quat",
    "tilt_planar_spec",
    "sloped_spec",
    "sloped_xml",
    "floor_normal",
    "measured_slope_deg",
    "floor_clearance",
    "quiet_compile",
]


@cache
def task_data(name: str) -> dict[str, Any]:
    """Load the JSON task spec ``name`` shipped in ``firl_torchrl/envs/data`` (top-level ``envs/``).

    Examples:
        >>> from firl_torchrl.envs.sloped import task_data
        >>> task_data("sloped_gym")["Hopper"]["gym_id"]
        'Hopper-v5'
    """
    path = resources.files("firl_torchrl.envs").joinpath("data", f"{name}.json")
    if not path.is_file():
        raise FileNotFoundError(
            f"task spec {name!r} not found at {path}; the package data of firl_torchrl.envs is "
            "missing (reinstall firl-torchrl)."
        )
    data = json.loads(path.read_text())
    data.pop("_doc", None)
    return data


#: robot name -> gymnasium/MjSpec description (from ``envs/sloped_gym.json``)
SLOPED_ROBOTS: dict[str, dict[str, Any]] = task_data("sloped_gym")


def _check_slope(slope_deg: float) -> float:
    try:
        value = float(slope_deg)
    except (TypeError, ValueError):
        raise TypeError(f"slope_deg must be a number of degrees, got {slope_deg!r}") from None
    if not math.isfinite(value) or abs(value) >= 45.0:
        raise ValueError(
            f"slope_deg must be finite and in (-45, 45) degrees, got slope_deg={slope_deg!r}; "
            "steeper floors are not walkable with these robots' friction."
        )
    return value


def slope_axes(slope_deg: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Uphill tangent ``t = (cos a, 0, sin a)`` and floor normal ``n = (-sin a, 0, cos a)``.

    Args:
        slope_deg: slope angle ``a`` in degrees; positive means ``+x`` goes uphill.

    Returns:
        ``(t, n)``, two ``[3]`` float64 unit vectors.

    Examples:
        >>> from firl_torchrl.envs.sloped import slope_axes
        >>> t, n = slope_axes(0.0)
        >>> t.tolist(), n.tolist()
        ([1.0, 0.0, 0.0], [-0.0, 0.0, 1.0])
    """
    a = math.radians(_check_slope(slope_deg))
    return (
        np.array([math.cos(a), 0.0, math.sin(a)]),
        np.array([-math.sin(a), 0.0, math.cos(a)]),
    )


def floor_quat(slope_deg: float) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` turning the floor by ``-slope`` about ``y``.

    A rotation by ``-a`` about ``y`` maps the plane's ``x`` axis to ``t`` and its ``z`` axis to
    ``n`` of :func:`slope_axes`.
    """
    a = math.radians(_check_slope(slope_deg))
    return np.array([math.cos(-a / 2), 0.0, math.sin(-a / 2), 0.0])


def floor_clearance(model: mujoco.MjModel, data: mujoco.MjData, floor: str = "floor") -> float:
    """Smallest signed distance (m) from any robot geom to the floor geom at ``data``'s state.

    Negative means penetration. Uses ``mujoco.mj_geomDistance`` on every geom not attached to
    the world body; ``data`` must have its kinematics computed (``mj_forward``).
    """
    floor_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, floor)
    if floor_id < 0:
        raise ValueError(f"floor={floor!r} is not a geom of this model")
    dists = [
        mujoco.mj_geomDistance(model, data, floor_id, g, 10.0, None)
        for g in range(model.ngeom)
        if model.geom_bodyid[g] != 0
    ]
    return float(min(dists))


def _clearance_of(spec: mujoco.MjSpec, floor: str) -> float:
    with quiet_compile():
        model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return floor_clearance(model, data, floor)


def tilt_planar_spec(
    spec: mujoco.MjSpec,
    slope_deg: float,
    *,
    floor: str = "floor",
    root_body: str = "torso",
    slide_x: str = "rootx",
    slide_z: str = "rootz",
) -> mujoco.MjSpec:
    """Tilt a planar walker's scene in place (see the module docstring) and return ``spec``.

    Args:
        spec: an ``MjSpec`` of a planar robot with world-frame slide joints ``slide_x``
            (axis ``x``) and ``slide_z`` (axis ``z``) in ``root_body`` and a plane ``floor``.
        slope_deg: slope in degrees, positive = forward goes uphill, in ``(-45, 45)``.
        floor, root_body, slide_x, slide_z: names in ``spec``.

    Returns:
        The same ``spec``, edited.
    """
    slope_deg = _check_slope(slope_deg)
    if slope_deg == 0.0:
        return spec
    try:
        floor_geom = spec.geom(floor)
        body = spec.body(root_body)
        jx, jz = spec.joint(slide_x), spec.joint(slide_z)
    except Exception as err:  # MjSpec raises on unknown names with differing types
        raise ValueError(
            f"spec lacks one of floor={floor!r}, root_body={root_body!r}, slide_x={slide_x!r}, "
            f"slide_z={slide_z!r}: {err}"
        ) from err
    for name, j in ((slide_x, jx), (slide_z, jz)):
        if j is None or j.type != mujoco.mjtJoint.mjJNT_SLIDE:
            raise ValueError(f"{name!r} must be a slide joint of {root_body!r}")
    if floor_geom is None or body is None:
        raise ValueError(f"spec lacks floor={floor!r} or root_body={root_body!r}")
    quat_kind = mujoco.mjtOrientation.mjORIENTATION_QUAT
    if body.alt.type != quat_kind or not np.allclose(np.asarray(body.quat), [1, 0, 0, 0]):
        raise ValueError(f"root_body={root_body!r} must be world-aligned (quat 1 0 0 0)")

    stock_clearance = _clearance_of(spec, floor)
    t, n = slope_axes(slope_deg)
    rot = np.array([[t[0], 0.0, n[0]], [0.0, 1.0, 0.0], [t[2], 0.0, n[2]]])  # x->t, z->n
    floor_geom.alt.type = quat_kind  # an XML zaxis=/euler= would override the quat
    floor_geom.quat = floor_quat(slope_deg)
    floor_geom.pos = rot @ np.asarray(floor_geom.pos)
    jx.axis = t
    jz.axis = n
    body.pos = rot @ np.asarray(body.pos)
    # the torso frame stays upright, so the feet move: restore the stock clearance along n
    shift = stock_clearance - _clearance_of(spec, floor)
    body.pos = np.asarray(body.pos) + shift * n
    jz.ref = float(jz.ref) + shift
    return spec


def _stock_xml_path(robot: str) -> Path:
    import gymnasium.envs.mujoco as gm

    return Path(gm.__file__).parent / "assets" / SLOPED_ROBOTS[robot]["xml"]


def _check_robot(robot: str) -> dict[str, Any]:
    if robot not in SLOPED_ROBOTS:
        raise ValueError(f"robot must be one of {sorted(SLOPED_ROBOTS)}, got robot={robot!r}")
    return SLOPED_ROBOTS[robot]


def sloped_spec(robot: str, slope_deg: float) -> mujoco.MjSpec:
    """The ``MjSpec`` of gymnasium's ``robot`` (``"Hopper"``, ...) on a ``slope_deg`` floor."""
    info = _check_robot(robot)
    spec = mujoco.MjSpec.from_file(str(_stock_xml_path(robot)))
    return tilt_planar_spec(
        spec,
        slope_deg,
        floor=info["floor"],
        root_body=info["root_body"],
        slide_x=info["slide_x"],
        slide_z=info["slide_z"],
    )


def _cache_dir() -> Path:
    root = os.environ.get("FIRL_TORCHRL_CACHE") or os.path.join(
        tempfile.gettempdir(), f"firl_torchrl_mjcf_{os.getuid() if hasattr(os, 'getuid') else 0}"
    )
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


@lru_cache(maxsize=64)
def sloped_xml(robot: str, slope_deg: float) -> str:
    """Path of the MJCF file of ``robot`` on a ``slope_deg`` floor (written once, cached).

    The file is what gymnasium's ``Hopper-v5`` etc. receive as ``xml_file=`` and what the
    batched env compiles, so both simulate the same model. The folder is
    ``$FIRL_TORCHRL_CACHE`` or a per-user folder under the system temp dir.

    Examples:
        >>> from firl_torchrl.envs.sloped import sloped_xml
        >>> sloped_xml("Hopper", 12.0).endswith(".xml")
        True
    """
    slope_deg = _check_slope(slope_deg)
    spec = sloped_spec(robot, slope_deg)
    with quiet_compile():
        spec.compile()
        xml = spec.to_xml()
    digest = hashlib.sha1(xml.encode()).hexdigest()[:12]
    path = _cache_dir() / f"{robot.lower()}_slope{slope_deg:+.3f}_{digest}.xml"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(xml)
        os.replace(tmp, path)  # atomic: parallel workers never read a half-written file
    return str(path)


def floor_normal(model: mujoco.MjModel, data: mujoco.MjData, floor: str = "floor") -> np.ndarray:
    """World-frame ``z`` axis of the ``floor`` geom (the plane normal) at ``data``'s state."""
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, floor)
    if gid < 0:
        raise ValueError(f"floor={floor!r} is not a geom of this model")
    return np.array(data.geom_xmat[gid]).reshape(3, 3)[:, 2].copy()


def measured_slope_deg(model: mujoco.MjModel, data: mujoco.MjData, floor: str = "floor") -> float:
    """Slope angle measured from the physics: angle between the floor normal and ``-gravity``.

    Unsigned (degrees); ``data`` must have its kinematics computed (``mj_forward``).
    """
    n = floor_normal(model, data, floor)
    g = np.asarray(model.opt.gravity, dtype=float)
    if not np.linalg.norm(g) > 0:
        raise ValueError("the model has zero gravity: the slope angle is undefined")
    cosang = float(np.clip(n @ (-g / np.linalg.norm(g)), -1.0, 1.0))
    return math.degrees(math.acos(cosang))
