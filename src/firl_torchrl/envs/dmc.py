r"""Sloped dm_control tasks through torchrl's ``DMControlEnv``.

``dmc/walker-{stand,walk,run}-slope<deg>`` and ``dmc/cheetah-run-slope<deg>``: the suite's
own XML (``walker.get_model_and_assets()``, ``cheetah.get_model_and_assets()``) is tilted with
the same MjSpec builder as the gymnasium walkers (:func:`~firl_torchrl.envs.sloped.tilt_planar_spec`:
floor normal ``n = (-sin a, 0, cos a)``, ``rootx`` along the uphill tangent
``t = (cos a, 0, sin a)``, ``rootz`` along ``n``, torso upright against gravity, stock foot
clearance), so positive angles make the forward direction go uphill.

The suite's reward keeps its meaning on the slope because the three physics quantities it
reads are measured in the slope frame (gravity is unchanged):

* walker ``torso_height()``: height of the torso above the tilted floor plane along its
  normal, ``(xpos - floor_pos) . n`` (the
  stock value is ``xpos_z``, the height above the flat floor);
* walker ``horizontal_velocity()`` and cheetah ``speed()``: centre-of-mass velocity along
  the slope, ``subtreelinvel . t`` (stock: the ``x`` component);
* walker ``torso_upright()`` stays ``xmat_zz`` (upright against gravity, the pose a walker
  balances in on a slope).

The observations are the suite's (walker: orientations, height, velocity; cheetah: position,
velocity), with the walker's ``height`` measured above the slope as above. Along-slope wind
(``wind=``) is applied to the torso in the task's ``before_step``.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from torchrl.envs import DMControlEnv
from torchrl.envs.libs.dm_control import DMControlWrapper

from firl_torchrl.envs.sloped import quiet_compile, slope_axes, task_data, tilt_planar_spec
from firl_torchrl.envs.task import TaskFinish
from firl_torchrl.envs.wind import Wind

__all__ = ["SlopedDMControlEnv", "sloped_dm_env", "build_one"]

DMC_TASKS: dict[str, Any] = task_data("sloped_dmc")


def _domain_info(domain: str, task: str) -> dict[str, Any]:
    key = f"{domain}-{task}"
    if key not in DMC_TASKS:
        raise ValueError(f"unknown dm_control task {key!r}; valid: {sorted(DMC_TASKS)}")
    return DMC_TASKS[key]


def sloped_dm_env(
    domain: str,
    task: str,
    slope_deg: float,
    *,
    wind: Any = None,
    random: Any = None,
):
    """A ``dm_control.rl.control.Environment`` of ``domain``/``task`` on a tilted floor.

    Args:
        domain: ``"walker"`` or ``"cheetah"``.
        task: ``"stand"``, ``"walk"``, ``"run"`` (walker) or ``"run"`` (cheetah).
        slope_deg: slope in degrees, positive = forward goes uphill.
        wind: ``None``, a steady along-slope force (N) or a :class:`~firl_torchrl.envs.wind.Wind`.
        random: the task's random state or seed (as in ``suite.load``).
    """
    from dm_control.rl import control
    from dm_control.suite import cheetah, walker

    info = _domain_info(domain, task)
    module = {"walker": walker, "cheetah": cheetah}[domain]
    xml, assets = module.get_model_and_assets()
    # the suite's <include file="./common/..."/> files
    include = {
        k.removeprefix("./"): v if isinstance(v, bytes) else v.encode() for k, v in assets.items()
    }
    spec = mujoco.MjSpec.from_string(xml, include=include)
    with quiet_compile():
        tilt_planar_spec(spec, slope_deg, floor=info["floor"], root_body="torso")
        spec.compile()
        xml = spec.to_xml()
    tangent, normal = slope_axes(slope_deg)
    wind_obj = Wind.from_override(wind)

    if domain == "walker":

        class Physics(walker.Physics):
            def torso_height(self):
                # distance to the compiled floor plane along its normal (stock: xpos_z)
                floor = self.named.data.geom_xpos[info["floor"]]
                n = self.named.data.geom_xmat[info["floor"]].reshape(3, 3)[:, 2]
                return np.dot(self.named.data.xpos["torso"] - floor, n)

            def horizontal_velocity(self):
                return np.dot(self.named.data.sensordata["torso_subtreelinvel"], tangent)

        base_task = walker.PlanarWalker
        task_kwargs = {"move_speed": info["move_speed"]}
    else:

        class Physics(cheetah.Physics):
            def speed(self):
                return np.dot(self.named.data.sensordata["torso_subtreelinvel"], tangent)

        base_task = cheetah.Cheetah
        task_kwargs = {}

    class SlopedTask(base_task):
        def initialize_episode(self, physics):
            self._gust = wind_obj.initial(self.random) if wind_obj is not None else 0.0
            super().initialize_episode(physics)

        def before_step(self, action, physics):
            super().before_step(action, physics)
            if wind_obj is not None:
                root = physics.model.name2id("torso", "body")
                physics.data.xfrc_applied[root, :3] = wind_obj.force(self._gust) * tangent

        def after_step(self, physics):
            super().after_step(physics)
            if wind_obj is not None:
                self._gust = wind_obj.advance(self._gust, self._control_dt, self.random)

    with quiet_compile():
        physics = Physics.from_xml_string(xml, assets)
    sloped_task = SlopedTask(random=random, **task_kwargs)
    env_kwargs = {"time_limit": info["time_limit"]}
    if info.get("control_timestep"):
        env_kwargs["control_timestep"] = info["control_timestep"]
    env = control.Environment(physics, sloped_task, **env_kwargs)
    sloped_task._control_dt = env.control_timestep()
    return env


class SlopedDMControlEnv(DMControlEnv):
    """torchrl ``DMControlEnv`` of a sloped dm_control task (see the module docstring).

    Args:
        env_name: ``"walker"`` or ``"cheetah"``.
        task_name: the suite task (``"walk"``, ``"run"``, ...).
        slope_deg: slope in degrees (positive = forward goes uphill).
        wind: ``None``, a steady along-slope force in N, or ``{"mean", "gust", "tau"}``.
        **kwargs: ``DMControlEnv`` arguments (``device``, ``from_pixels``, ...).

    Examples:
        >>> from firl_torchrl.envs.dmc import SlopedDMControlEnv
        >>> env = SlopedDMControlEnv("walker", "walk", slope_deg=5.0)
        >>> sorted(env.observation_spec.keys())
        ['height', 'orientations', 'velocity']
    """

    def __init__(
        self, env_name: str, task_name: str, slope_deg: float, wind: Any = None, **kwargs: Any
    ) -> None:
        _domain_info(env_name, task_name)
        kwargs["slope_deg"] = float(slope_deg)
        kwargs["wind"] = wind
        super().__init__(env_name, task_name, **kwargs)

    def _check_kwargs(self, kwargs: dict) -> None:
        _domain_info(kwargs["env_name"], kwargs["task_name"])

    def _build_env(
        self,
        env_name: str,
        task_name: str,
        _seed: int | None = None,
        slope_deg: float = 0.0,
        wind: Any = None,
        **kwargs: Any,
    ):
        self.env_name, self.task_name = env_name, task_name
        self.slope_deg = slope_deg
        from_pixels = kwargs.pop("from_pixels", False)
        pixels_only = kwargs.pop("pixels_only", False)
        camera_id = kwargs.pop("camera_id", 0)
        random = np.random.RandomState(_seed) if _seed is not None else None
        env = sloped_dm_env(env_name, task_name, slope_deg, wind=wind, random=random)
        return DMControlWrapper._build_env(
            self,
            env,
            _seed=_seed,
            from_pixels=from_pixels,
            pixels_only=pixels_only,
            camera_id=camera_id,
            **kwargs,
        )

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(env={self.env_name}, task={self.task_name}, "
            f"slope_deg={self.slope_deg}, batch_size={self.batch_size})"
        )


def build_one(
    *,
    domain: str,
    task: str,
    angle: str,
    slope_deg: float | None = None,
    wind: Any = None,
    seed: int | None = None,
    device: Any = "cpu",
    max_episode_steps: int | None = None,
    target_distance: float | None = None,
) -> tuple[SlopedDMControlEnv, TaskFinish]:
    """The registry's ``build_one`` of ``dmc/<domain>-<task>-slope<angle>`` (one env).

    The registry batches it with a ``SerialEnv`` of finished workers (``num_envs``).

    Examples:
        >>> from firl_torchrl.envs.dmc import build_one
        >>> env, finish = build_one(domain="walker", task="walk", angle="5")
        >>> finish.root_body, finish.cat_keys
        ('torso', ('orientations', 'height', 'velocity'))
    """
    info = _domain_info(domain, task)
    angle_deg = float(angle) if slope_deg is None else float(slope_deg)
    env = SlopedDMControlEnv(domain, task, slope_deg=angle_deg, wind=wind, device=device)
    if seed is not None:
        env.set_seed(seed)
    steps = info["max_episode_steps"] if max_episode_steps is None else max_episode_steps
    return env, TaskFinish(
        forward=tuple(slope_axes(angle_deg)[0]),
        max_episode_steps=steps,
        target_distance=info["target_distance"] if target_distance is None else target_distance,
        root_body="torso",
        floor_geom=info["floor"],
        cat_keys=tuple(env.observation_spec.keys()),
    )
