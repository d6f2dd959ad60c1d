r"""The sloped walkers as gymnasium ids: ``gymnasium.make("firl/SlopedHopper-12-v0")``.

Importing this module registers, once, in gymnasium's registry:

* ``firl/SlopedHopper-12-v0``, ``firl/SlopedWalker2d-5-v0``, ``firl/SlopedHalfCheetah-5-v0``
  (the registered sloped tasks of :func:`~firl_torchrl.envs.make_env`; angles, robots and
  horizons from ``envs/data/sloped_gym.json``);
* their stress-test variants ``firl/SlopedHopper-12-wind-v0``, ``firl/SlopedWalker2d-5-wind-v0``
  and ``firl/SlopedHalfCheetah-5-wind-v0`` (:data:`GYM_STRESS_IDS`): the same envs with the
  gusts of :func:`~firl_torchrl.envs.sloped_gym.stress_wind` and, on HalfCheetah, a flip
  ending the episode (:class:`~firl_torchrl.envs.sloped_gym.FlipTermination`), as the
  ``-wind`` tasks of :func:`~firl_torchrl.envs.make_env`.

Each id builds the **stock** gymnasium v5 env (``Hopper-v5``'s ``HopperEnv``, ...) on the
MJCF of :func:`~firl_torchrl.envs.sloped.sloped_xml` (the same file the torchrl backends
simulate), in gymnasium's usual wrappers (``TimeLimit`` at the task's horizon,
``OrderEnforcing``, ``PassiveEnvChecker``). Observation, action, reward and termination are
the stock env's; the reward has no Finsler cost (that is a torchrl transform).

Keyword arguments of ``gymnasium.make(id, ...)``:

* ``slope_deg``: the slope in degrees, in (-45, 45) (replaces the id's angle; positive: the
  forward direction goes uphill);
* ``wind``: ``None``, a steady along-slope force in N, or ``{"mean", "gust", "tau"}``
  (:class:`~firl_torchrl.envs.wind.Wind`); applied by
  :class:`~firl_torchrl.envs.sloped_gym.AlongSlopeWind`, its gusts re-seeded by
  ``reset(seed=...)``;
* every keyword of the stock v5 env but ``xml_file`` (``forward_reward_weight``,
  ``reset_noise_scale``, ``frame_skip``, ``render_mode``, ...), and gymnasium's own
  ``max_episode_steps`` / ``disable_env_checker``.

gymnasium 1.x has no plugin discovery (``load_plugin_envs`` and the ``gymnasium.envs``
entry-point group were removed in 1.0), so a process that has not imported this module names
it in the id, gymnasium's ``"module:id"`` form, which imports it first:

``gymnasium.make("firl_torchrl.envs.gym_ids:firl/SlopedHopper-12-v0")``.

Examples:
    >>> import gymnasium as gym
    >>> import firl_torchrl.envs.gym_ids  # registers the ids
    >>> env = gym.make("firl/SlopedHopper-12-v0")
    >>> type(env.unwrapped).__name__, env.spec.max_episode_steps
    ('HopperEnv', 1000)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape
    (11,)
"""

from __future__ import annotations

import difflib
import inspect
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import load_env_creator

from firl_torchrl.envs.sloped import SLOPED_ROBOTS, slope_axes, sloped_xml
from firl_torchrl.envs.sloped_gym import AlongSlopeWind
from firl_torchrl.envs.wind import Wind

__all__ = ["GYM_IDS", "GYM_STRESS_IDS", "NAMESPACE", "make_sloped_env", "register_gym_ids"]

NAMESPACE = "firl"
VERSION = 0

#: keywords of gymnasium's ``MujocoEnv`` that the v5 envs take through ``**kwargs``
_MUJOCO_ENV_KWARGS = (
    "render_mode",
    "width",
    "height",
    "camera_id",
    "camera_name",
    "max_geom",
    "visual_options",
)
#: keywords this module adds to the stock env's
_OWN_KWARGS = ("slope_deg", "wind")


def gym_id(robot: str, slope_deg: float) -> str:
    """``firl/Sloped<robot>-<deg>-v0``, the angle as the task id writes it (``12``, ``7.5``)."""
    return f"{NAMESPACE}/Sloped{robot}-{slope_deg:g}-v{VERSION}"


#: gymnasium id -> ``(robot, slope_deg)`` of the registered sloped tasks
GYM_IDS: dict[str, tuple[str, float]] = {
    gym_id(robot, float(info["default_slope_deg"])): (robot, float(info["default_slope_deg"]))
    for robot, info in SLOPED_ROBOTS.items()
}
#: gymnasium id -> ``(robot, slope_deg)`` of the stress test's ``-wind`` variants
GYM_STRESS_IDS: dict[str, tuple[str, float]] = {
    env_id.replace(f"-v{VERSION}", f"-wind-v{VERSION}"): value for env_id, value in GYM_IDS.items()
}


def _stock_class(robot: str) -> Any:
    return load_env_creator(gym.spec(SLOPED_ROBOTS[robot]["gym_id"]).entry_point)


def _valid_kwargs(robot: str) -> list[str]:
    params = inspect.signature(_stock_class(robot)).parameters
    stock = [p for p, v in params.items() if v.kind is not v.VAR_KEYWORD and p != "xml_file"]
    return [*_OWN_KWARGS, *stock, *_MUJOCO_ENV_KWARGS]


def _check_kwargs(robot: str, kwargs: dict[str, Any]) -> None:
    stock_id = SLOPED_ROBOTS[robot]["gym_id"]
    if "xml_file" in kwargs:
        raise TypeError(
            f"xml_file={kwargs['xml_file']!r}: the sloped tasks generate their MJCF from "
            f"slope_deg; pass slope_deg=<degrees> instead, or use "
            f"gymnasium.make({stock_id!r}, xml_file=...) for a model of your own."
        )
    valid = _valid_kwargs(robot)
    for name, value in kwargs.items():
        if name not in valid:
            close = difflib.get_close_matches(name, valid, n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise TypeError(
                f"unknown keyword {name}={value!r} for the sloped {robot}.{hint} Valid keywords: "
                f"{valid} (plus gymnasium.make's max_episode_steps and disable_env_checker)."
            )


class _SeededWind(AlongSlopeWind):
    """:class:`AlongSlopeWind` whose gusts restart from ``reset(seed=s)``'s seed.

    gymnasium's contract (and ``check_env``'s determinism check) wants a seeded reset to fix
    the whole episode; the base wrapper draws gusts from a generator seeded only once.
    """

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng([seed, 104729])
        return super().reset(seed=seed, options=options)


def make_sloped_env(
    robot: str, slope_deg: float | None = None, wind: Any = None, **kwargs: Any
) -> gym.Env:
    """The stock gymnasium v5 ``robot`` env on a ``slope_deg`` floor (no gymnasium wrappers).

    What the registered ids' entry points call; ``gymnasium.make`` adds ``TimeLimit`` and its
    checkers.

    Args:
        robot: ``"Hopper"``, ``"Walker2d"`` or ``"HalfCheetah"``.
        slope_deg: slope in degrees in (-45, 45); ``None``: the task's default angle.
        wind: ``None``, a steady along-slope force in N, or a mapping ``{"mean", "gust",
            "tau"}`` (see :class:`~firl_torchrl.envs.wind.Wind`).
        **kwargs: keywords of the stock v5 env (not ``xml_file``).

    Examples:
        >>> from firl_torchrl.envs.gym_ids import make_sloped_env
        >>> env = make_sloped_env("Walker2d", slope_deg=-3.0, wind=10.0)
        >>> type(env).__name__, type(env.unwrapped).__name__
        ('_SeededWind', 'Walker2dEnv')
    """
    if robot not in SLOPED_ROBOTS:
        raise ValueError(f"robot must be one of {sorted(SLOPED_ROBOTS)}, got robot={robot!r}")
    info = SLOPED_ROBOTS[robot]
    _check_kwargs(robot, kwargs)
    if slope_deg is None:
        slope_deg = float(info["default_slope_deg"])
    xml_file = sloped_xml(robot, slope_deg)  # checks slope_deg (a number in (-45, 45))
    wind_obj = Wind.from_override(wind)
    env = _stock_class(robot)(xml_file=xml_file, **kwargs)
    if wind_obj is not None:
        env = _SeededWind(env, wind_obj, slope_axes(slope_deg)[0], info["root_body"])
    return env


class _Creator:
    """The entry point of one robot's ids: a picklable, importable ``make_sloped_env``.

    It carries the stock env's ``metadata`` so that ``gymnasium.make`` handles
    ``render_mode`` as for the stock ids. ``stress``: the ``-wind`` variant (the stress
    test's gusts unless ``wind=`` is given, and HalfCheetah's flip as a fall).
    """

    def __init__(self, robot: str, stress: bool = False) -> None:
        self.robot, self.stress = robot, stress

    @property
    def metadata(self) -> dict[str, Any]:
        return _stock_class(self.robot).metadata

    def __call__(self, **kwargs: Any) -> gym.Env:
        if not self.stress:
            return make_sloped_env(self.robot, **kwargs)
        from firl_torchrl.envs.sloped_gym import FlipTermination, stress_wind

        slope = float(kwargs.get("slope_deg", SLOPED_ROBOTS[self.robot]["default_slope_deg"]))
        kwargs.setdefault("wind", stress_wind(self.robot, slope))
        env = make_sloped_env(self.robot, **kwargs)
        return FlipTermination(env) if self.robot == "HalfCheetah" else env


SlopedHopper = _Creator("Hopper")
SlopedWalker2d = _Creator("Walker2d")
SlopedHalfCheetah = _Creator("HalfCheetah")
SlopedHopperWind = _Creator("Hopper", stress=True)
SlopedWalker2dWind = _Creator("Walker2d", stress=True)
SlopedHalfCheetahWind = _Creator("HalfCheetah", stress=True)


def register_gym_ids() -> list[str]:
    """Register :data:`GYM_IDS` and :data:`GYM_STRESS_IDS` in gymnasium (idempotent) and
    return them.

    The entry points are strings (``"firl_torchrl.envs.gym_ids:SlopedHopper"``), so vector
    envs' worker processes import this module by themselves.

    Examples:
        >>> from firl_torchrl.envs.gym_ids import register_gym_ids
        >>> register_gym_ids()[:3]
        ['firl/SlopedHopper-12-v0', 'firl/SlopedWalker2d-5-v0', 'firl/SlopedHalfCheetah-5-v0']
        >>> register_gym_ids()[3:]
        ['firl/SlopedHopper-12-wind-v0', 'firl/SlopedWalker2d-5-wind-v0', 'firl/SlopedHalfCheetah-5-wind-v0']
    """
    ids = [(i, r, a, "") for i, (r, a) in GYM_IDS.items()]
    ids += [(i, r, a, "Wind") for i, (r, a) in GYM_STRESS_IDS.items()]
    for env_id, robot, angle, variant in ids:
        entry_point = f"{__name__}:Sloped{robot}{variant}"
        spec = gym.registry.get(env_id)
        if spec is not None and spec.entry_point == entry_point:
            continue
        gym.register(
            id=env_id,
            entry_point=entry_point,
            max_episode_steps=int(SLOPED_ROBOTS[robot]["max_episode_steps"]),
            kwargs={"slope_deg": angle},
        )
    return [*GYM_IDS, *GYM_STRESS_IDS]


register_gym_ids()
