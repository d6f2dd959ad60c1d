r"""The sloped gymnasium walkers as a task family: ``Sloped<Robot>-<deg>``.

Two backends build the same task: ``"batched"`` (default; :class:`~firl_torchrl.envs.batched.
SlopedGymBatchEnv`, ``num_envs`` sims in one TensorDict step) and ``"gymnasium"`` (torchrl's
``GymWrapper`` around ``gym.make("Hopper-v5", xml_file=...)``, one sim per env; the registry
batches it with a ``SerialEnv`` of finished workers). Along-slope wind reaches the gymnasium
backend through :class:`AlongSlopeWind`, a gymnasium wrapper applied before torchrl wraps the
env.

**The stress test** (``Sloped<Robot>-<deg>-wind``): the same robot and slope with along-slope
gusts, ``Wind(mean=0, gust=g, tau=0.5)``, ``g = STRESS_GUST_FRACTION * m g sin(slope)`` from
the model's total mass :func:`stress_wind` (about 4.0 N on SlopedHopper-12, 1.5 N on
SlopedHalfCheetah-5; on SlopedWalker2d-5 the rule's 2.5 N doubled to 5.1 N by its PPO pilot,
which fell in none of 50 episodes at 2.5 N; the rule and the pilots:
docs/notes/2026-12-25_stress-test.md). HalfCheetah never falls in gymnasium; in its ``-wind``
variant a flip (the torso pitched past vertical, ``|rooty| > FLIP_LIMIT``) ends the episode, so
the task has a terminal event for the risk premium to price. An explicit ``wind=`` override
replaces the task's gusts.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from torchrl.envs import EnvBase

from firl_torchrl.envs.sloped import SLOPED_ROBOTS, slope_axes, sloped_xml
from firl_torchrl.envs.task import TaskFinish, check_int
from firl_torchrl.envs.wind import Wind

__all__ = [
    "AlongSlopeWind",
    "BACKENDS",
    "FLIP_LIMIT",
    "FlipTermination",
    "STRESS_GUST_FRACTION",
    "STRESS_TAU",
    "build_one",
    "batches_itself",
    "stress_wind",
]

BACKENDS = ("batched", "gymnasium")

#: the stress test's gust std as a fraction of ``m g sin(slope)`` (pre-registered 2026-12-25 from
#: a PPO pilot on SlopedHopper-12 before any FiRL run under gusts; ../shared/studies/mujoco-stress)
STRESS_GUST_FRACTION = 0.125
#: per-robot correction of the fraction, fixed by each robot's own PPO pilot before any FiRL run
#: on it (docs/notes/2026-12-25_stress-test.md): x2 if PPO falls in under 5% of its episodes,
#: x0.5 if it never reaches the goal
STRESS_GUST_SCALE = {"Hopper": 1.0, "Walker2d": 2.0, "HalfCheetah": 1.0}
# Walker2d x2: its PPO pilot (seed 0, 1M frames, 50 deterministic episodes at 2.53 N) fell in 0
# of 50 episodes, under the rule's 5% (2026-12-25, before any FiRL run on it)
#: the gusts' correlation time (s)
STRESS_TAU = 0.5
#: HalfCheetah's ``-wind`` variant ends an episode when ``|rooty|`` (the torso's pitch against
#: the floor, rad) exceeds this: the torso past vertical
FLIP_LIMIT = 0.5 * math.pi


@functools.cache
def _total_mass_weight(robot: str, angle_deg: float) -> float:
    """``m g`` of the sloped model (N): the sum of its body masses times ``|gravity|``."""
    from firl_torchrl.envs.sloped import quiet_compile

    with quiet_compile():
        model = mujoco.MjModel.from_xml_path(sloped_xml(robot, angle_deg))
    return float(model.body_mass.sum() * np.linalg.norm(model.opt.gravity))


def stress_wind(robot: str, angle_deg: float) -> Wind:
    r"""The stress test's gusts on ``Sloped<robot>-<angle>-wind``: ``Wind(mean=0, gust=g,
    tau=STRESS_TAU)`` with

    .. math:: g = c_\mathrm{robot}\; 0.125\; m\, |g|\, \sin|\theta|,

    ``m`` the model's total mass, ``theta`` the slope and ``c_robot`` the per-robot correction
    of :data:`STRESS_GUST_SCALE` (1 unless the robot's PPO pilot moved it).

    Examples:
        >>> from firl_torchrl.envs.sloped_gym import stress_wind
        >>> round(stress_wind("Hopper", 12.0).gust, 2)
        4.03
    """
    g = STRESS_GUST_FRACTION * STRESS_GUST_SCALE[robot]
    g *= _total_mass_weight(robot, float(angle_deg)) * abs(math.sin(math.radians(angle_deg)))
    return Wind(mean=0.0, gust=g, tau=STRESS_TAU)


class FlipTermination(gym.Wrapper):
    """Ends a gymnasium planar walker's episode (``terminated=True``) when the torso's pitch
    ``|qpos[2]|`` exceeds ``limit`` (the gymnasium backend's form of the ``-wind`` HalfCheetah
    rule; the batched backend applies it in :class:`~firl_torchrl.envs.batched.SlopedGymBatchEnv`).
    """

    def __init__(self, env: gym.Env, limit: float = FLIP_LIMIT) -> None:
        super().__init__(env)
        self.limit = float(limit)

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        flipped = abs(float(self.env.unwrapped.data.qpos[2])) > self.limit
        return obs, reward, bool(terminated or flipped), truncated, info


class AlongSlopeWind(gym.Wrapper):
    """Along-slope wind on a gymnasium MuJoCo env's root body (see :class:`~firl_torchrl.envs.wind.Wind`).

    Before each step the force ``wind.force(x) * tangent`` is written to the root body's
    ``xfrc_applied``; the gust state ``x`` follows the exact OU transition over the env's
    ``dt``, drawn from its own generator (seeded ``seed``).

    Args:
        env: a gymnasium MuJoCo env.
        wind: the :class:`~firl_torchrl.envs.wind.Wind`.
        tangent: ``[3]`` along-slope uphill direction.
        root_body: the body the force acts on.
        seed: seed of the gusts' generator (``None``: fresh entropy).

    Examples:
        >>> import gymnasium as gym
        >>> from firl_torchrl.envs.sloped_gym import AlongSlopeWind
        >>> from firl_torchrl.envs.wind import Wind
        >>> env = AlongSlopeWind(gym.make("Hopper-v5"), Wind(mean=20.0), (1.0, 0.0, 0.0), "torso")
        >>> _ = env.reset(seed=0)
        >>> _ = env.step(env.action_space.sample())
        >>> float(env.unwrapped.data.xfrc_applied[env.root_id, 0])
        20.0
    """

    def __init__(
        self, env: gym.Env, wind: Wind, tangent: Any, root_body: str, seed: int | None = None
    ) -> None:
        super().__init__(env)
        u = env.unwrapped
        self.wind, self.tangent = wind, np.asarray(tangent, dtype=float)
        self.root_id = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_BODY, root_body)
        self._rng = np.random.default_rng(seed)
        self._x = wind.initial(self._rng)

    def reset(self, **kwargs: Any):
        self._x = self.wind.initial(self._rng)
        return self.env.reset(**kwargs)

    def step(self, action: Any):
        u = self.env.unwrapped
        u.data.xfrc_applied[self.root_id, :3] = self.wind.force(self._x) * self.tangent
        out = self.env.step(action)
        self._x = self.wind.advance(self._x, u.dt, self._rng)
        return out


def batches_itself(overrides: dict[str, Any]) -> bool:
    """Whether ``backend`` steps ``num_envs`` sims itself (``"batched"``) or needs workers."""
    backend = overrides.get("backend", "batched")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be 'batched' or 'gymnasium', got backend={backend!r}")
    return backend == "batched"


def _gymnasium_env(
    robot: str,
    angle: float,
    wind: Any,
    seed: int | None,
    device: Any,
    gym_kwargs: dict,
    flip_limit: float | None = None,
) -> EnvBase:
    from torchrl.envs import GymEnv, GymWrapper

    info = SLOPED_ROBOTS[robot]
    wind_obj = Wind.from_override(wind)
    if wind_obj is None and flip_limit is None:
        env = GymEnv(info["gym_id"], xml_file=sloped_xml(robot, angle), device=device, **gym_kwargs)
    else:
        # gymnasium wrappers go inside before torchrl wraps (GymEnv's own kwargs: no checker)
        inner = gym.make(
            info["gym_id"],
            xml_file=sloped_xml(robot, angle),
            disable_env_checker=True,
            **gym_kwargs,
        )
        if wind_obj is not None:
            gust_seed = None if seed is None else seed + 104729
            inner = AlongSlopeWind(
                inner, wind_obj, slope_axes(angle)[0], info["root_body"], gust_seed
            )
        if flip_limit is not None:
            inner = FlipTermination(inner, flip_limit)
        env = GymWrapper(inner, device=device)
    if seed is not None:
        env.set_seed(seed)
    return env


def build_one(
    *,
    robot: str,
    angle: str,
    stress: str | None = None,
    slope_deg: float | None = None,
    wind: Any = None,
    num_envs: int | None = None,
    seed: int | None = None,
    device: Any = "cpu",
    backend: str = "batched",
    max_episode_steps: int | None = None,
    target_distance: float | None = None,
    gym_kwargs: dict | None = None,
) -> tuple[EnvBase, TaskFinish]:
    """The registry's ``build_one`` of ``Sloped<robot>-<angle>`` (see ``make_env``).

    ``num_envs`` reaches the ``"batched"`` backend only (the registry gives the
    ``"gymnasium"`` backend one sim per worker). ``stress="-wind"`` (the id's suffix) adds the
    stress test's gusts (:func:`stress_wind`, unless ``wind`` is given) and, for HalfCheetah,
    the flip termination (:data:`FLIP_LIMIT`).

    Examples:
        >>> from firl_torchrl.envs.sloped_gym import build_one
        >>> env, finish = build_one(robot="Hopper", angle="12", num_envs=2)
        >>> env.batch_size, finish.root_body, finish.max_episode_steps
        (torch.Size([2]), 'torso', 1000)
    """
    from firl_torchrl.envs.batched import SlopedGymBatchEnv

    info = SLOPED_ROBOTS[robot]
    angle_deg = float(angle) if slope_deg is None else float(slope_deg)
    steps = info["max_episode_steps"] if max_episode_steps is None else max_episode_steps
    steps = check_int("max_episode_steps", steps)
    gym_kwargs = dict(gym_kwargs or {})
    flip_limit = None
    if stress:
        if wind is None:
            wind = stress_wind(robot, angle_deg)
        if robot == "HalfCheetah":
            flip_limit = FLIP_LIMIT
    if batches_itself({"backend": backend}):
        env = SlopedGymBatchEnv(
            robot,
            angle_deg,
            num_envs,
            wind=wind,
            seed=seed,
            device=device,
            flip_limit=flip_limit,
            **gym_kwargs,
        )
    else:
        env = _gymnasium_env(robot, angle_deg, wind, seed, device, gym_kwargs, flip_limit)
    return env, TaskFinish(
        forward=tuple(slope_axes(angle_deg)[0]),
        max_episode_steps=steps,
        target_distance=info["target_distance"] if target_distance is None else target_distance,
        root_body=info["root_body"],
        floor_geom=info["floor"],
    )
