r"""Batched MuJoCo envs: one TensorDict step advances ``N`` ``MjData`` of one ``MjModel``.

TorchRL's per-step overhead (spec checks, TensorDict building, transforms) is paid once per
batch instead of once per simulation, which is what lets a sloped Hopper inside TorchRL run
several times faster than ``GymEnv`` around gymnasium's ``Hopper-v5``
(``benchmarks/env_throughput.py``).

:class:`SlopedGymBatchEnv` reproduces gymnasium's v5 ``Hopper`` / ``Walker2d`` /
``HalfCheetah`` step, reward, termination and reset exactly (the formulas of
``gymnasium/envs/mujoco/{hopper,walker2d,half_cheetah}_v5.py``, with gymnasium's own default
arguments read from those classes); ``tests/test_envs_mujoco.py`` checks equality against
gymnasium for the same actions and initial states, and after ``set_seed(s)`` sim ``i`` resets
like gymnasium's ``env.reset(seed=s + i)``. The one omission is gymnasium's
``mj_rnePostConstraint`` after each step: it only fills ``cacc``/``cfrc_*``, which no
observation or reward of these tasks reads, and leaves the state untouched.

Every env here implements ``mujoco_handles()`` (the protocol ``MujocoKinematics`` reads).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from firl_torchrl.envs.sloped import SLOPED_ROBOTS, quiet_compile, slope_axes, sloped_xml
from firl_torchrl.envs.task import check_num_envs
from firl_torchrl.envs.wind import Wind  # re-exported: firl_torchrl.envs.batched.Wind

__all__ = ["Wind", "GymLocomotionRules", "gym_rules", "SlopedGymBatchEnv"]


class GymLocomotionRules:
    """gymnasium v5's reward, termination, observation and reset rules for one robot.

    The numbers are gymnasium's own defaults, read from the ``__init__`` signature of
    ``HopperEnv`` / ``Walker2dEnv`` / ``HalfCheetahEnv`` (``overrides`` replace them, as
    keyword arguments of ``gym.make`` would); the structure (which checks apply, whether
    ``qvel`` is clipped, uniform or normal velocity noise) follows each ``*_v5.py``.
    """

    _CLASSES = {
        "Hopper": "gymnasium.envs.mujoco.hopper_v5:HopperEnv",
        "Walker2d": "gymnasium.envs.mujoco.walker2d_v5:Walker2dEnv",
        "HalfCheetah": "gymnasium.envs.mujoco.half_cheetah_v5:HalfCheetahEnv",
    }

    def __init__(self, robot: str, **overrides: Any) -> None:
        import importlib

        if robot not in self._CLASSES:
            raise ValueError(f"robot must be one of {sorted(self._CLASSES)}, got {robot!r}")
        module, cls_name = self._CLASSES[robot].split(":")
        cls = getattr(importlib.import_module(module), cls_name)
        params = {
            k: p.default
            for k, p in inspect.signature(cls.__init__).parameters.items()
            if p.default is not inspect.Parameter.empty
        }
        unknown = set(overrides) - set(params)
        if unknown:
            raise ValueError(
                f"unknown {cls_name} argument(s) {sorted(unknown)}; valid: {sorted(params)}"
            )
        params.update(overrides)
        if not params.get("exclude_current_positions_from_observation", True):
            raise ValueError(
                "exclude_current_positions_from_observation=False is not supported here; the "
                "x position is in the physics keys (root_pos)."
            )
        self.robot = robot
        self.params = params
        self.frame_skip = int(params["frame_skip"])
        self.forward_reward_weight = float(params["forward_reward_weight"])
        self.ctrl_cost_weight = float(params["ctrl_cost_weight"])
        self.healthy_reward = float(params.get("healthy_reward", 0.0))
        self.terminate_when_unhealthy = bool(params.get("terminate_when_unhealthy", False))
        self.reset_noise_scale = float(params["reset_noise_scale"])
        # hopper_v5 / walker2d_v5 clip qvel to [-10, 10] in _get_obs; half_cheetah_v5 does not
        self.clip_qvel = robot in ("Hopper", "Walker2d")
        # half_cheetah_v5 draws qvel noise from scale * N(0, 1); the others from U(-s, s)
        self.normal_qvel_noise = robot == "HalfCheetah"
        self.has_health = robot in ("Hopper", "Walker2d")

    def observation(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """``concat(qpos[..., 1:], clip(qvel, -10, 10))`` (no clip for HalfCheetah)."""
        vel = np.clip(qvel, -10, 10) if self.clip_qvel else qvel
        return np.concatenate((qpos[..., 1:], vel), axis=-1)

    def is_healthy(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """gymnasium's ``is_healthy`` (strict inequalities), batched over leading dims."""
        if not self.has_health:
            return np.ones(qpos.shape[:-1], dtype=bool)
        z, angle = qpos[..., 1], qpos[..., 2]
        min_z, max_z = self.params["healthy_z_range"]
        min_a, max_a = self.params["healthy_angle_range"]
        healthy = (min_z < z) & (z < max_z) & (min_a < angle) & (angle < max_a)
        if self.robot == "Hopper":  # state_vector()[2:] inside healthy_state_range
            lo, hi = self.params["healthy_state_range"]
            state = np.concatenate((qpos, qvel), axis=-1)[..., 2:]
            healthy &= np.all((lo < state) & (state < hi), axis=-1)
        return healthy

    def reward(self, x_velocity: np.ndarray, action: np.ndarray, healthy: np.ndarray) -> np.ndarray:
        """``w_fwd * dx/dt + healthy * healthy_reward - w_ctrl * sum(action^2)``."""
        ctrl_cost = self.ctrl_cost_weight * np.sum(np.square(action), axis=-1)
        forward = self.forward_reward_weight * x_velocity
        if self.has_health:
            forward = forward + healthy * self.healthy_reward
        return forward - ctrl_cost

    def reset_state(
        self, init_qpos: np.ndarray, init_qvel: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """gymnasium's ``reset_model`` draws, in the same order from the same generator."""
        s = self.reset_noise_scale
        qpos = init_qpos + rng.uniform(low=-s, high=s, size=init_qpos.shape[0])
        if self.normal_qvel_noise:
            qvel = init_qvel + s * rng.standard_normal(init_qvel.shape[0])
        else:
            qvel = init_qvel + rng.uniform(low=-s, high=s, size=init_qvel.shape[0])
        return qpos, qvel


def gym_rules(robot: str, **overrides: Any) -> GymLocomotionRules:
    """Shorthand for :class:`GymLocomotionRules`."""
    return GymLocomotionRules(robot, **overrides)


def _seed_rng(seed: int | None) -> np.random.Generator:
    # identical to gymnasium.utils.seeding.np_random(seed)
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))


class MujocoBatchEnv(EnvBase):
    """Plumbing shared by our envs that step ``N`` ``MjData`` of one ``MjModel`` per TensorDict
    step (:class:`SlopedGymBatchEnv`, :class:`~firl_torchrl.envs.spot.SpotTerrainEnv`).

    The base owns the batch (``num_envs``: ``None`` = unbatched, batch ``[]``; else ``[N]``),
    the partial reset through the ``"_reset"`` mask, and the TensorDicts of reset and step.
    Subclasses set ``model`` and ``datas`` (one per sim, batch order), call
    :meth:`_make_batch_specs`, and implement three hooks on numpy rows:

    * ``_reset_sim(i)``: reset sim ``i`` (draws from ``_rngs[i]``, seeded ``seed + i``);
    * ``_step_sims(action) -> (reward [N], terminated [N] bool)``: advance every sim by one
      env step with ``action`` ``[N, nu]`` (the policy's values, not yet cast or clipped);
    * ``_observation() -> [N, obs_dim]`` (float64).

    Args:
        num_envs: number of simulations (``None``: one, unbatched).
        device: torch device of the outputs (the physics runs on CPU).
    """

    def __init__(self, num_envs: int | None = None, *, device: Any = "cpu") -> None:
        num_envs = check_num_envs(num_envs)
        self._n = 1 if num_envs is None else num_envs
        batch = torch.Size([]) if num_envs is None else torch.Size([num_envs])
        super().__init__(device=device, batch_size=batch)
        self._rngs = [_seed_rng(None) for _ in range(self._n)]

    def _reset_sim(self, index: int) -> None:
        raise NotImplementedError

    def _step_sims(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _observation(self) -> np.ndarray:
        raise NotImplementedError

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        if tensordict is not None and "_reset" in tensordict.keys():
            indices = np.flatnonzero(tensordict["_reset"].reshape(-1).cpu().numpy())
        else:
            indices = range(self._n)
        for i in indices:
            self._reset_sim(int(i))
        false = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            {
                "observation": self._out(self._observation(), torch.float64),
                "done": false,
                "terminated": false.clone(),
                "truncated": false.clone(),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict["action"].detach().reshape(self._n, -1).cpu().numpy()
        reward, terminated = self._step_sims(action)
        term = self._out(terminated[:, None], torch.bool)
        return TensorDict(
            {
                "observation": self._out(self._observation(), torch.float64),
                "reward": self._out(reward[:, None], torch.float32),
                "done": term.clone(),
                "terminated": term,
                "truncated": torch.zeros_like(term),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def mujoco_handles(self) -> list[tuple[mujoco.MjModel, mujoco.MjData]]:
        """``(MjModel, MjData)`` per simulation, in batch order (read by MujocoKinematics)."""
        return [(self.model, d) for d in self.datas]

    def _make_batch_specs(self, obs_dim: int, low: Any, high: Any) -> None:
        """float64 ``observation [..., obs_dim]``, float32 actions in ``[low, high]``, the
        float32 reward and the ``done`` / ``terminated`` / ``truncated`` flags."""
        b = self.batch_size
        shape = (*b, self.model.nu)
        self.action_spec = Bounded(
            low=torch.as_tensor(low, dtype=torch.float32).expand(shape).clone(),
            high=torch.as_tensor(high, dtype=torch.float32).expand(shape).clone(),
            shape=shape,
            dtype=torch.float32,
            device=self.device,
        )
        self.observation_spec = Composite(
            observation=Unbounded((*b, obs_dim), dtype=torch.float64, device=self.device),
            shape=b,
            device=self.device,
        )
        self.reward_spec = Unbounded((*b, 1), dtype=torch.float32, device=self.device)
        done = Categorical(2, shape=(*b, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=done, terminated=done.clone(), truncated=done.clone(), shape=b, device=self.device
        )

    def _out(self, arr: np.ndarray, dtype: torch.dtype) -> torch.Tensor:
        """``[N, ...]`` numpy rows as a tensor on the env's device (``N`` squeezed if unbatched)."""
        t = torch.from_numpy(np.ascontiguousarray(arr)).to(dtype)
        if not self.batch_size:
            t = t.squeeze(0)
        return t.to(self.device) if self.device != torch.device("cpu") else t

    def _set_seed(self, seed: int | None) -> None:
        self._rngs = [_seed_rng(None if seed is None else seed + i) for i in range(self._n)]


class SlopedGymBatchEnv(MujocoBatchEnv):
    """``num_envs`` sloped gymnasium walkers stepped in one TensorDict step.

    Same model, observation, reward and termination as ``gym.make("Hopper-v5",
    xml_file=sloped_xml("Hopper", slope_deg))`` (likewise ``Walker2d``, ``HalfCheetah``);
    ``max_episode_steps`` truncation is left to a ``StepCounter`` (``make_env`` adds it).

    Args:
        robot: ``"Hopper"``, ``"Walker2d"`` or ``"HalfCheetah"``.
        slope_deg: slope in degrees; positive means forward goes uphill.
        num_envs: number of simulations; ``None`` gives an unbatched env (``batch_size=[]``).
        wind: ``None``, a steady along-slope force (N) or a :class:`Wind` / mapping.
        seed: seed of the reset noise and gusts (sim ``i`` uses ``seed + i``).
        device: torch device of the outputs (the physics runs on CPU).
        flip_limit: ``None`` (gymnasium's rules), or a pitch in radians: the episode also
            terminates when ``|qpos[2]|`` (the torso's pitch against the floor) exceeds it (the
            ``-wind`` HalfCheetah's flip, :data:`~firl_torchrl.envs.sloped_gym.FLIP_LIMIT`).
        **gym_kwargs: gymnasium ``*Env`` arguments (``ctrl_cost_weight``, ...).

    Examples:
        >>> from firl_torchrl.envs.batched import SlopedGymBatchEnv
        >>> env = SlopedGymBatchEnv("Hopper", 12.0, num_envs=4, seed=0)
        >>> td = env.rollout(3)
        >>> td["next", "observation"].shape
        torch.Size([4, 3, 11])
        >>> len(env.mujoco_handles())
        4
    """

    def __init__(
        self,
        robot: str,
        slope_deg: float,
        num_envs: int | None = None,
        *,
        wind: Any = None,
        seed: int | None = None,
        device: str | torch.device = "cpu",
        flip_limit: float | None = None,
        **gym_kwargs: Any,
    ) -> None:
        if robot not in SLOPED_ROBOTS:
            raise ValueError(f"robot must be one of {sorted(SLOPED_ROBOTS)}, got robot={robot!r}")
        super().__init__(num_envs, device=device)
        self.robot, self.slope_deg = robot, float(slope_deg)
        self.rules = GymLocomotionRules(robot, **gym_kwargs)
        self.xml_file = sloped_xml(robot, self.slope_deg)
        with quiet_compile():
            self.model = mujoco.MjModel.from_xml_path(self.xml_file)
        self.datas = [mujoco.MjData(self.model) for _ in range(self._n)]
        self.init_qpos = self.datas[0].qpos.ravel().copy()
        self.init_qvel = self.datas[0].qvel.ravel().copy()
        self.dt = self.model.opt.timestep * self.rules.frame_skip
        self.wind = Wind.from_override(wind)
        if flip_limit is not None and not (0.0 < float(flip_limit) < math.inf):
            raise ValueError(
                f"flip_limit must be a positive pitch in radians or None, got flip_limit={flip_limit!r}."
            )
        self.flip_limit = None if flip_limit is None else float(flip_limit)
        self.tangent, self.normal = slope_axes(self.slope_deg)
        self._root = mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_BODY, SLOPED_ROBOTS[robot]["root_body"]
        )
        self._gust = np.zeros(self._n)
        self._qpos = np.zeros((self._n, self.model.nq))
        self._qvel = np.zeros((self._n, self.model.nv))
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        low, high = self.model.actuator_ctrlrange.T.astype(np.float32)
        self._make_batch_specs(self.model.nq - 1 + self.model.nv, low, high)

    # ------------------------------------------------------------------ helpers
    def set_state(self, index: int, qpos: Sequence[float], qvel: Sequence[float]) -> None:
        """Set sim ``index`` to ``(qpos, qvel)`` like gymnasium's ``MujocoEnv.set_state``."""
        d = self.datas[index]
        d.qpos[:] = np.asarray(qpos, dtype=np.float64)
        d.qvel[:] = np.asarray(qvel, dtype=np.float64)
        mujoco.mj_forward(self.model, d)
        self._qpos[index] = d.qpos
        self._qvel[index] = d.qvel

    def observation_of(self, index: int) -> np.ndarray:
        """gymnasium's ``_get_obs`` for sim ``index`` (float64)."""
        return self.rules.observation(self._qpos[index], self._qvel[index])

    # ------------------------------------------------------------------ reset / step hooks
    def _reset_sim(self, index: int) -> None:
        mujoco.mj_resetData(self.model, self.datas[index])
        qpos, qvel = self.rules.reset_state(self.init_qpos, self.init_qvel, self._rngs[index])
        self.set_state(index, qpos, qvel)
        if self.wind is not None:
            self._gust[index] = self.wind.initial(self._rngs[index])

    def _observation(self) -> np.ndarray:
        return self.rules.observation(self._qpos, self._qvel)

    def _step_sims(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        action = action.astype(np.float32, copy=False)
        model, fs = self.model, self.rules.frame_skip
        x_before = self._qpos[:, 0].copy()
        wind = self.wind
        for i, d in enumerate(self.datas):
            d.ctrl[:] = action[i]
            if wind is not None:
                d.xfrc_applied[self._root, :3] = wind.force(self._gust[i]) * self.tangent
            mujoco.mj_step(model, d, nstep=fs)
            self._qpos[i] = d.qpos
            self._qvel[i] = d.qvel
            if wind is not None:
                self._gust[i] = wind.advance(self._gust[i], self.dt, self._rngs[i])
        x_velocity = (self._qpos[:, 0] - x_before) / self.dt
        healthy = self.rules.is_healthy(self._qpos, self._qvel)
        reward = self.rules.reward(x_velocity, action, healthy)
        terminated = (
            ~healthy if self.rules.terminate_when_unhealthy else np.zeros(self._n, dtype=bool)
        )
        if self.flip_limit is not None:
            terminated = terminated | (np.abs(self._qpos[:, 2]) > self.flip_limit)
        return reward, terminated
