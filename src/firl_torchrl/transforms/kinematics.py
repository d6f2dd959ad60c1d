"""``MujocoKinematics``: read the live MuJoCo state of the env a transform wraps.

This is the only place in firl-torchrl that touches ``MjModel``/``MjData`` on behalf of the
cost. It writes the ``("physics", ...)`` keys of :mod:`firl_torchrl.keys`, which
:class:`~firl_torchrl.transforms.FinslerTransform` then reads as plain TensorDict entries.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import EnvBase, Transform
from torchrl.envs.batched_envs import BatchedEnvBase

from firl_torchrl import keys
from firl_torchrl._compat import set_validated, wrapped_env

__all__ = ["MujocoKinematics", "mujoco_handles"]

_FIX = (
    "MujocoKinematics reads the physics of one simulator, so it must sit inside each worker: "
    "build the worker as `TransformedEnv(GymEnv(...), MujocoKinematics())` in the "
    "create_env_fn you pass to SerialEnv/ParallelEnv, then append FinslerTransform wherever "
    "you like (inside or outside)."
)


def mujoco_handles(env: EnvBase) -> list[tuple[mujoco.MjModel, mujoco.MjData]]:
    """The ``(MjModel, MjData)`` pairs behind a (non-batched-wrapper) TorchRL env.

    Resolution order: ``env.mujoco_handles()`` (the protocol of firl-torchrl's own envs: one
    pair per sim in batch order), a gymnasium MuJoCo env inside ``GymEnv``
    (``unwrapped.model/data``), a dm_control env inside ``DMControlEnv`` (``physics``).

    Raises:
        RuntimeError: for SerialEnv/ParallelEnv (the physics lives in the workers) or an env
            without MuJoCo state.
    """
    if isinstance(env, BatchedEnvBase):
        raise RuntimeError(f"MujocoKinematics was placed around a {type(env).__name__}. {_FIX}")
    if hasattr(env, "mujoco_handles"):
        return list(env.mujoco_handles())
    inner = wrapped_env(env)
    unwrapped = getattr(inner, "unwrapped", None)
    if unwrapped is not None and hasattr(unwrapped, "model") and hasattr(unwrapped, "data"):
        if isinstance(unwrapped.model, mujoco.MjModel):
            return [(unwrapped.model, unwrapped.data)]
    physics = getattr(inner, "physics", None)
    if physics is not None and hasattr(physics, "model"):
        return [(physics.model.ptr, physics.data.ptr)]
    raise RuntimeError(
        f"MujocoKinematics found no MuJoCo state in {type(env).__name__}. It supports torchrl "
        "GymEnv (gymnasium MuJoCo tasks), DMControlEnv, and envs exposing "
        "`mujoco_handles() -> [(MjModel, MjData), ...]`. For an env without physics, use "
        "FinslerTransform(velocity_key=...) alone."
    )


def _unit(x: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """``x / |x|``, or zeros when ``|x| <= eps`` (no direction)."""
    n = math.sqrt(float(x @ x))
    return x / n if n > eps else np.zeros_like(x)


def _rows_unit(x: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """Each row of ``x [N, 3]`` divided by its norm; rows with norm ``<= eps`` become zeros."""
    norm = np.sqrt((x * x).sum(-1, keepdims=True))
    return np.where(norm > eps, x / np.where(norm > eps, norm, 1.0), 0.0)


def _layout(nv: int, extras: bool) -> dict[str, tuple[int, ...]]:
    """The per-sim shape of each entry of the ``"physics"`` sub-TensorDict."""
    shapes = {"qvel": (nv,), "mass_matrix": (nv, nv)}
    shapes.update({k: (3,) for k in ("body_linvel", "up", "normal", "heading")})
    if extras:
        shapes.update(power=(1,), contact_force=(1,), root_pos=(3,))
    return shapes


class MujocoKinematics(Transform):
    r"""Writes the physics keys the Finsler cost needs, read from the live MuJoCo state.

    At every reset and step, for each simulator of the wrapped env, it refreshes the
    position-dependent quantities at the *current* state (``mj_kinematics``, ``mj_comPos``,
    ``mj_makeM``, ``mj_comVel``: after ``mj_step`` they belong to the previous substep) and
    writes, as float32 with the env's batch dims ``...``:

    * ``("physics", "qvel")`` ``[..., nv]``: generalised velocity;
    * ``("physics", "mass_matrix")`` ``[..., nv, nv]``: ``mj_fullM`` at the current state;
    * ``("physics", "body_linvel")`` ``[..., 3]``: root-body linear velocity, world frame
      (``mj_objectVelocity``; ``cvel`` is about the subtree CoM, not the body);
    * ``("physics", "normal")`` ``[..., 3]``: z-axis of the floor geom in the world frame
      (against gravity when there is no floor geom);
    * ``("physics", "up")`` ``[..., 3]``: against-gravity projected into the tangent plane,
      normalised; zeros on flat ground (no uphill direction, so no drift cost);
    * ``("physics", "heading")`` ``[..., 3]``: root-body x-axis projected into the tangent
      plane, normalised;
    * with ``extras=True``: ``("physics", "power")`` ``[..., 1]`` =
      ``sum_j |actuator_force_j * actuator_velocity_j|`` (W, at the end of the env step),
      ``("physics", "contact_force")`` ``[..., 1]`` = the largest contact normal force (N),
      ``("physics", "root_pos")`` ``[..., 3]``.

    The transform only reads the state: the recomputed quantities are the ones
    ``mj_step`` recomputes anyway, so trajectories are unchanged.

    It needs one simulator's state, so it must sit inside each worker of a
    :class:`~torchrl.envs.SerialEnv` / :class:`~torchrl.envs.ParallelEnv`; placed around
    a batched env it raises a ``RuntimeError`` naming that fix. Envs that step several
    ``MjData`` per TensorDict step expose ``mujoco_handles()`` (see :func:`mujoco_handles`).
    It has no inverse and cannot run on stored data (use ``FinslerTransform`` there).

    Args:
        root_body: name or id of the body whose velocity and heading are used (default
            ``1``, the first body after the world: Hopper's/Walker's torso).
        floor_geom: name of the terrain geom whose z-axis is the terrain normal; ``None``
            (or a model without it) uses the against-gravity direction.
        normal_noise_deg: standard deviation (degrees) of a random tilt applied to the
            *reported* normal (perception noise; the physics is untouched); ``up`` and
            ``heading`` are derived from the noisy normal.
        seed: seed of the noise generator.
        extras: also write power, contact force and root position (the evaluation keys).

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from firl_torchrl import MujocoKinematics, FinslerTransform
        >>> env = TransformedEnv(GymEnv("Hopper-v5"), MujocoKinematics())
        >>> env.append_transform(FinslerTransform())  # doctest: +ELLIPSIS
        TransformedEnv(...)
        >>> td = env.rollout(3)
        >>> td["next", "physics", "mass_matrix"].shape, td["next", "finsler_cost"].shape
        (torch.Size([3, 6, 6]), torch.Size([3, 1]))
    """

    def __init__(
        self,
        root_body: str | int = 1,
        floor_geom: str | None = "floor",
        normal_noise_deg: float = 0.0,
        seed: int | None = None,
        extras: bool = True,
    ) -> None:
        if not (math.isfinite(normal_noise_deg) and normal_noise_deg >= 0):
            raise ValueError(
                f"normal_noise_deg must be a finite non-negative angle in degrees, got "
                f"{normal_noise_deg!r}. Use 0 for exact normals."
            )
        self.root_body = root_body
        self.floor_geom = floor_geom
        self.normal_noise_deg = float(normal_noise_deg)
        self.extras = extras
        self._rng = np.random.default_rng(seed)
        self._shapes: dict[str, tuple[int, ...]] = {}
        super().__init__(
            in_keys=[], out_keys=list(keys.COST_KEYS + (keys.EXTRA_KEYS if extras else ()))
        )
        self.__dict__["_handles"] = None
        self.__dict__["_ids"] = None
        self.__dict__["_last"] = None

    # -- resolution -------------------------------------------------------------------
    def _base_env(self) -> EnvBase:
        parent = self.parent
        if parent is None:
            raise RuntimeError(
                "MujocoKinematics is not attached to an env. Use it as "
                "TransformedEnv(env, MujocoKinematics()); it cannot run on stored data."
            )
        return parent.base_env

    def _resolve(self) -> list:
        handles = self.__dict__.get("_handles")
        if handles is None:
            handles = mujoco_handles(self._base_env())
            nvs = {m.nv for m, _ in handles}
            if len(nvs) != 1:
                raise RuntimeError(f"all simulators of one env must share nv, got {sorted(nvs)}.")
            ids = {}
            for m, _ in handles:
                if id(m) in ids:
                    continue
                if isinstance(self.root_body, str):
                    root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, self.root_body)
                    if root < 0:
                        names = [m.body(i).name for i in range(m.nbody)]
                        raise ValueError(
                            f"root_body={self.root_body!r} is not a body of the model; bodies: {names}."
                        )
                else:
                    root = int(self.root_body)
                    if not 0 < root < m.nbody:
                        raise ValueError(
                            f"root_body={root} is out of range: the model has bodies 1..{m.nbody - 1}."
                        )
                floor = -1
                if self.floor_geom is not None:
                    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, self.floor_geom)
                gravity = np.array(m.opt.gravity, dtype=np.float64)
                against = _unit(-gravity) if np.linalg.norm(gravity) > 0 else np.array([0, 0, 1.0])
                ids[id(m)] = (root, floor, against, m.nu > 0)
            floors = {v[1] >= 0 for v in ids.values()}
            againsts = {tuple(np.round(v[2], 9)) for v in ids.values()}
            if len(floors) != 1 or len(againsts) != 1:
                raise RuntimeError(
                    "all simulators of one env must share gravity and the presence of the floor "
                    f"geom {self.floor_geom!r}."
                )
            self.__dict__["_handles"] = handles
            self.__dict__["_ids"] = ids
            self.__dict__["_has_floor"] = floors.pop()
            self.__dict__["_against"] = next(iter(ids.values()))[2]
            self._shapes = _layout(handles[0][0].nv, self.extras)
        return handles

    def reset_parent(self) -> None:
        self.__dict__["_handles"] = None
        super().reset_parent()

    # -- the per-sim computation --------------------------------------------------------
    def _noisy(self, normal: np.ndarray) -> np.ndarray:
        """Tilt each row of ``normal [N, 3]`` by an angle ~ N(0, sigma) about a random
        tangent axis (Rodrigues' rotation; the axis is orthogonal to the normal)."""
        n = normal.shape[0]
        axis = _rows_unit(np.cross(normal, self._rng.normal(size=(n, 3))))
        angle = math.radians(self.normal_noise_deg) * self._rng.normal(size=(n, 1))
        return normal * np.cos(angle) + np.cross(axis, normal) * np.sin(angle)

    def _gather(self, m: mujoco.MjModel, d: mujoco.MjData, raw: dict, i: int) -> None:
        """Copy sim ``i``'s raw MuJoCo quantities, refreshed at the current state."""
        root, floor, _, actuated = self.__dict__["_ids"][id(m)]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_makeM(m, d)
        mujoco.mj_comVel(m, d)
        raw["qvel"][i] = d.qvel
        mujoco.mj_fullM(m, d, raw["mass_matrix"][i])
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, root, raw["vel6"][i], 0)
        if floor >= 0:
            raw["floor_xmat"][i] = d.geom_xmat[floor]
        raw["root_xmat"][i] = d.xmat[root]
        if self.extras:
            if actuated:
                raw["power"][i] = float(np.abs(d.actuator_force * d.actuator_velocity).sum())
            peak = 0.0
            if d.ncon:
                f6 = np.empty(6)
                for c in range(d.ncon):
                    mujoco.mj_contactForce(m, d, c, f6)
                    peak = max(peak, abs(f6[0]))
            raw["contact_force"][i] = peak
            raw["root_pos"][i] = d.xpos[root]

    def _write(
        self,
        tensordict: TensorDictBase,
        rows: list[int] | None = None,
        previous: TensorDictBase | None = None,
    ) -> TensorDictBase:
        """Write the physics keys of every sim, or only of ``rows`` (the others copied from
        ``previous``, the entries this transform wrote last)."""
        handles = self._resolve()
        batch = tensordict.batch_size
        if len(handles) != math.prod(batch):
            raise RuntimeError(
                f"the env has batch size {tuple(batch)} but exposes {len(handles)} simulators."
            )
        if rows is not None:
            handles = [handles[i] for i in rows]
        n = len(handles)
        nv = self._shapes["qvel"][0]
        raw = {
            "qvel": np.empty((n, nv)),
            "mass_matrix": np.empty((n, nv, nv)),
            "vel6": np.empty((n, 6)),
            "floor_xmat": np.empty((n, 9)),
            "root_xmat": np.empty((n, 9)),
        }
        if self.extras:
            raw.update(power=np.zeros((n, 1)), contact_force=np.empty((n, 1)))
            raw["root_pos"] = np.empty((n, 3))
        for i, (m, d) in enumerate(handles):
            self._gather(m, d, raw, i)
        # the geometry, vectorised over the sims (row-major xmat: column k is [k, k+3, k+6])
        against = self.__dict__["_against"]
        if self.__dict__["_has_floor"]:
            normal = raw["floor_xmat"][:, 2::3]
        else:
            normal = np.broadcast_to(against, (n, 3))
        if self.normal_noise_deg > 0:
            normal = self._noisy(np.ascontiguousarray(normal))
        up = against - (normal @ against)[:, None] * normal
        up = _rows_unit(up, eps=1e-6)
        heading = raw["root_xmat"][:, 0::3]
        heading = _rows_unit(heading - (heading * normal).sum(-1, keepdims=True) * normal)
        out = {
            "qvel": raw["qvel"],
            "mass_matrix": raw["mass_matrix"],
            "body_linvel": raw["vel6"][:, 3:],
            "up": up,
            "normal": normal,
            "heading": heading,
        }
        if self.extras:
            out.update(
                power=raw["power"], contact_force=raw["contact_force"], root_pos=raw["root_pos"]
            )
        # fresh float32 arrays every call, so the tensors never alias an earlier step's data
        if rows is None:
            source = {
                k: torch.from_numpy(a.astype(np.float32).reshape(*batch, *self._shapes[k]))
                for k, a in out.items()
            }
        else:
            index = torch.as_tensor(rows)
            source = {}
            for k, a in out.items():
                full = previous[k].reshape(-1, *self._shapes[k]).clone()
                full[index] = torch.from_numpy(a.astype(np.float32))
                source[k] = full.reshape(*batch, *self._shapes[k])
        self.__dict__["_last"] = source
        physics = tensordict.get(keys.PHYSICS, None)
        if physics is None:
            set_validated(tensordict, keys.PHYSICS, source, batch, tensordict.device)
        else:
            physics.update(source)
        return tensordict

    # -- Transform API --------------------------------------------------------------------
    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._write(next_tensordict)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        # A partial reset (batched sims, "_reset" mask) refreshes only the sims being reset:
        # TorchRL keeps the other envs' step data and discards their rows of the reset output,
        # which are filled with the values written last so that later transforms see valid data.
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        previous = self.__dict__.get("_last")
        if mask is not None and previous is not None and tensordict_reset.batch_dims:
            flat = mask.reshape(tensordict_reset.batch_size.numel(), -1).any(-1)
            if not flat.all():
                return self._write(tensordict_reset, flat.nonzero().squeeze(-1).tolist(), previous)
        return self._write(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(
            "MujocoKinematics reads live physics and cannot be applied to stored or hand-built "
            "TensorDicts (replay buffers, nn.Sequential). Record its keys while collecting and "
            "relabel them offline with FinslerTransform."
        )

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        parent = self.parent
        if parent is not None and isinstance(parent.base_env, BatchedEnvBase):
            raise RuntimeError(
                f"MujocoKinematics was placed around a {type(parent.base_env).__name__}. {_FIX}"
            )
        self._resolve()
        batch = observation_spec.shape
        device = observation_spec.device

        def spec(*shape: int) -> Unbounded:
            return Unbounded(shape=(*batch, *shape), dtype=torch.float32, device=device)

        for name, shape in self._shapes.items():
            observation_spec[keys.PHYSICS, name] = spec(*shape)
        return observation_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(root_body={self.root_body!r}, floor_geom={self.floor_geom!r}, "
            f"normal_noise_deg={self.normal_noise_deg}, extras={self.extras})"
        )
