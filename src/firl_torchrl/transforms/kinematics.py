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


def _rows_unit_into(x: np.ndarray, eps: float = 1e-9) -> None:
    """Divide each row of ``x [N, 3]`` by its norm in place; rows with norm ``<= eps``
    become zeros."""
    norm = np.sqrt(np.einsum("ij,ij->i", x, x))
    small = norm <= eps
    if small.any():
        norm[small] = 1.0
        x[small] = 0.0
    x /= norm[:, None]


def _tangent_units(
    normal: np.ndarray, against: np.ndarray, hx: np.ndarray, up: np.ndarray, heading: np.ndarray
) -> None:
    """One sim's ``up`` and ``heading`` (the rows of :meth:`MujocoKinematics._geometry`),
    written into ``up`` / ``heading`` with Python floats."""
    n0, n1, n2 = normal.tolist()
    a0, a1, a2 = against.tolist()
    h0, h1, h2 = hx.tolist()
    for (x0, x1, x2), out, eps in (((a0, a1, a2), up, 1e-6), ((h0, h1, h2), heading, 1e-9)):
        dot = x0 * n0 + x1 * n1 + x2 * n2
        x0, x1, x2 = x0 - dot * n0, x1 - dot * n1, x2 - dot * n2
        norm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        out[:] = (x0 / norm, x1 / norm, x2 / norm) if norm > eps else (0.0, 0.0, 0.0)


def _layout(nv: int, extras: bool) -> dict[str, tuple[int, ...]]:
    """The per-sim shape of each entry of the ``"physics"`` sub-TensorDict, in buffer order."""
    shapes = {"qvel": (nv,), "mass_matrix": (nv, nv)}
    shapes.update({k: (3,) for k in ("body_linvel", "up", "normal", "heading")})
    if extras:
        shapes.update(power=(1,), contact_force=(1,), root_pos=(3,))
    return shapes


class _Buffer:
    """The float64 scratch one call of ``MujocoKinematics`` fills for ``n`` sims.

    One flat array, key-major: each output key owns the contiguous block ``[n, *shape]``
    (so every float32 tensor cut from the cast copy is a contiguous view), followed by the
    two scratch blocks that are not written out (``vel6``, the 6-D object velocity, and
    ``hx``, the root body's x-axis). It is reused across calls; the float32 copy is fresh.
    """

    def __init__(self, n: int, shapes: dict[str, tuple[int, ...]]) -> None:
        blocks = {**shapes, "vel6": (6,), "hx": (3,)}
        sizes = {k: n * math.prod(s) for k, s in blocks.items()}
        self.out_size = sum(sizes[k] for k in shapes)
        self.flat = np.zeros(sum(sizes.values()))
        self.offsets: dict[str, tuple[int, int]] = {}
        self.views: dict[str, np.ndarray] = {}
        offset = 0
        for k, s in blocks.items():
            self.offsets[k] = (offset, sizes[k])
            self.views[k] = self.flat[offset : offset + sizes[k]].reshape(n, *s)
            offset += sizes[k]
        self.f6 = np.empty(6)
        self.names = list(shapes)
        self.sizes = [sizes[k] for k in shapes]
        self._shapes = shapes
        self._views: dict[tuple[int, ...], list] = {}

    def view_shapes(self, lead: tuple[int, ...]) -> list:
        """Per output key, the shape ``(*lead, *shape)`` its 1-D block must be viewed as, or
        ``None`` where the block already has it (a ``view`` is a torch dispatch per key)."""
        out = self._views.get(lead)
        if out is None:
            out = []
            for k, size in zip(self.names, self.sizes):
                shape = (*lead, *self._shapes[k])
                out.append(None if shape == (size,) else shape)
            self._views[lead] = out
        return out


class MujocoKinematics(Transform):
    r"""Writes the physics keys the Finsler cost needs, read from the live MuJoCo state.

    At every reset and step, for each simulator of the wrapped env, it writes, as float32 with
    the env's batch dims ``...``:

    * ``("physics", "qvel")`` ``[..., nv]``: generalised velocity;
    * ``("physics", "mass_matrix")`` ``[..., nv, nv]``: the joint-space mass matrix
      (``mj_fullM``);
    * ``("physics", "body_linvel")`` ``[..., 3]``: root-body linear velocity, world frame
      (``mj_objectVelocity``; ``cvel`` is about the subtree CoM, not the body);
    * ``("physics", "normal")`` ``[..., 3]``: z-axis of the floor geom in the world frame
      (against gravity when there is no floor geom);
    * ``("physics", "up")`` ``[..., 3]``: against-gravity projected into the tangent plane,
      normalised; zeros on flat ground (no uphill direction, so no drift cost);
    * ``("physics", "heading")`` ``[..., 3]``: root-body x-axis projected into the tangent
      plane, normalised;
    * with ``extras=True``: ``("physics", "power")`` ``[..., 1]`` =
      ``sum_j |actuator_force_j * actuator_velocity_j|`` (W),
      ``("physics", "contact_force")`` ``[..., 1]`` = the largest contact normal force (N),
      ``("physics", "root_pos")`` ``[..., 3]``.

    **Which state each key is from.** ``mj_step`` ends by integrating: afterwards ``qpos`` and
    ``qvel`` are the post-step state :math:`x_{t+1}`, while everything ``mj_forward``
    computes (``qM``, ``xpos``/``xmat``, ``cvel``, ``actuator_force``/``actuator_velocity``,
    the contacts and their forces) is left from the step's *last forward pass*: the
    pre-integration state of the last substep (:math:`x_{t+1}` minus one substep ``h``:
    Euler/implicit integrators), or RK4's last stage :math:`x_0 + h k_3` (which agrees with
    :math:`x_{t+1}` to second order in ``h``).

    * ``exact=False`` reads that last forward pass as it is (no MuJoCo call):
      ``qvel`` is post-step, ``mass_matrix``, ``body_linvel``, ``heading`` and ``root_pos``
      belong to the last forward pass. So the energy term
      :math:`\sqrt{\dot q^\top M \dot q}` pairs the post-step velocity with the mass matrix of
      one substep earlier: against ``exact=True`` the per-step relative error of the
      Finsler cost stays within 1% on the RK4 robots and 6% on the Euler ones
      (``tests/test_kinematics_fast.py``; the measured errors per robot:
      docs/bench_transform_overhead.md). dm_control's ``Physics.step`` ends with ``mj_step1``, so there the
      last forward pass already is the post-step state.
    * ``exact=True`` (default) refreshes the position and velocity quantities at
      :math:`x_{t+1}` first (``mj_kinematics``, ``mj_comPos``, ``mj_makeM``, ``mj_comVel``),
      so ``mass_matrix``, ``body_linvel``, ``heading`` and ``root_pos`` are those of
      ``qpos`` / ``qvel``. It is the default because it is nearly free next to the env step (the
      timings: docs/notes/2026-12-23_house.md).

    In both modes ``power`` and ``contact_force`` come from the last forward pass (the forces
    MuJoCo applied during that substep, not recomputed), ``normal`` and ``up`` from the floor
    geom (static, so the same in both), and a reset is always refreshed (``exact``
    applies to steps only): fast and exact agree exactly at reset.

    The transform only reads the state (the refresh recomputes only quantities the next
    ``mj_step`` recomputes anyway), so trajectories are the same in both modes.

    Per step it fills one reused float64 buffer for all sims and keys, casts it to one fresh
    float32 tensor (never aliased with an earlier step's data), and writes the keys as
    contiguous views of it.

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
        exact: refresh the kinematics and the mass matrix at the post-step state before
            reading them (``True``, default), or read the step's last forward pass as MuJoCo
            left it (``False``, one substep old; see above).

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
        exact: bool = True,
    ) -> None:
        if not isinstance(exact, (bool, np.bool_)):
            raise TypeError(
                f"exact must be True (refresh at the post-step state) or False (read the "
                f"step's last forward pass), got exact={exact!r}."
            )
        if not isinstance(extras, (bool, np.bool_)):
            raise TypeError(f"extras must be True or False, got extras={extras!r}.")
        if not (math.isfinite(normal_noise_deg) and normal_noise_deg >= 0):
            raise ValueError(
                f"normal_noise_deg must be a finite non-negative angle in degrees, got "
                f"{normal_noise_deg!r}. Use 0 for exact normals."
            )
        self.root_body = root_body
        self.floor_geom = floor_geom
        self.normal_noise_deg = float(normal_noise_deg)
        self.extras = bool(extras)
        self.exact = bool(exact)
        self._rng = np.random.default_rng(seed)
        self._shapes: dict[str, tuple[int, ...]] = {}
        super().__init__(
            in_keys=[], out_keys=list(keys.COST_KEYS + (keys.EXTRA_KEYS if extras else ()))
        )
        self.__dict__["_handles"] = None
        self.__dict__["_ids"] = None
        self.__dict__["_last"] = None
        self.__dict__["_scratch"] = {}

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
            self.__dict__["_scratch"] = {}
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

    def _buffer(self, n: int) -> _Buffer:
        buffers = self.__dict__["_scratch"]
        buf = buffers.get(n)
        if buf is None:
            buf = buffers[n] = _Buffer(n, self._shapes)
        return buf

    def _gather(self, handles: list, buf: _Buffer, refresh: bool) -> None:
        """Copy each sim's raw MuJoCo quantities into ``buf`` (float64), refreshing the
        kinematics at the current ``qpos``/``qvel`` first when ``refresh``."""
        ids = self.__dict__["_ids"]
        v = buf.views
        qvel, mass, vel6, normal, hx = v["qvel"], v["mass_matrix"], v["vel6"], v["normal"], v["hx"]
        extras = self.extras
        if extras:
            power, contact, root_pos, f6 = v["power"], v["contact_force"], v["root_pos"], buf.f6
        body = mujoco.mjtObj.mjOBJ_BODY
        for i, (m, d) in enumerate(handles):
            root, floor, _, actuated = ids[id(m)]
            if refresh:
                mujoco.mj_kinematics(m, d)
                mujoco.mj_comPos(m, d)
                mujoco.mj_makeM(m, d)
                mujoco.mj_comVel(m, d)
            qvel[i] = d.qvel
            mujoco.mj_fullM(m, d, mass[i])
            mujoco.mj_objectVelocity(m, d, body, root, vel6[i], 0)
            if floor >= 0:
                normal[i] = d.geom_xmat[floor, 2::3]
            hx[i] = d.xmat[root, 0::3]
            if extras:
                if actuated:
                    power[i, 0] = np.abs(d.actuator_force * d.actuator_velocity).sum()
                peak = 0.0
                for c in range(d.ncon):
                    mujoco.mj_contactForce(m, d, c, f6)
                    peak = max(peak, abs(f6[0]))
                contact[i, 0] = peak
                root_pos[i] = d.xpos[root]

    def _geometry(self, buf: _Buffer) -> None:
        """``body_linvel``, ``normal`` (noisy if asked), ``up`` and ``heading`` in ``buf``,
        vectorised over the sims (row-major ``xmat``: column k is ``[k, k+3, k+6]``)."""
        v = buf.views
        against = self.__dict__["_against"]
        normal = v["normal"]
        if not self.__dict__["_has_floor"]:
            normal[:] = against
        if self.normal_noise_deg > 0:
            normal[:] = self._noisy(normal)
        v["body_linvel"][:] = v["vel6"][:, 3:]
        if normal.shape[0] == 1:  # one sim: Python floats beat a dozen numpy calls on [1, 3]
            _tangent_units(normal[0], against, v["hx"][0], v["up"][0], v["heading"][0])
            return
        up = v["up"]
        np.multiply(normal, (normal @ against)[:, None], out=up)
        np.subtract(against, up, out=up)
        _rows_unit_into(up, eps=1e-6)
        heading, hx = v["heading"], v["hx"]
        np.multiply(normal, np.einsum("ij,ij->i", hx, normal)[:, None], out=heading)
        np.subtract(hx, heading, out=heading)
        _rows_unit_into(heading)

    def _write(
        self,
        tensordict: TensorDictBase,
        rows: list[int] | None = None,
        previous: TensorDictBase | None = None,
    ) -> TensorDictBase:
        """The reset writer: every sim, or only ``rows``, refreshed at the current state."""
        return self._fill(tensordict, rows, previous, refresh=True)

    def _fill(
        self,
        tensordict: TensorDictBase,
        rows: list[int] | None,
        previous: TensorDictBase | None,
        refresh: bool,
    ) -> TensorDictBase:
        """Write the physics keys of every sim, or only of ``rows`` (the others copied from
        ``previous``, the entries this transform wrote last), refreshing the kinematics at
        the current state first when ``refresh``."""
        handles = self._resolve()
        batch = tensordict.batch_size
        if len(handles) != math.prod(batch):
            raise RuntimeError(
                f"the env has batch size {tuple(batch)} but exposes {len(handles)} simulators."
            )
        if rows is not None:
            handles = [handles[i] for i in rows]
        n = len(handles)
        buf = self._buffer(n)
        self._gather(handles, buf, refresh)
        self._geometry(buf)
        # one fresh float32 copy per call, so the tensors never alias an earlier step's data
        flat = torch.from_numpy(buf.flat[: buf.out_size].astype(np.float32))
        lead = tuple(batch) if rows is None else (n,)
        source = {
            k: part if shape is None else part.view(shape)
            for k, part, shape in zip(
                buf.names, flat.split(buf.sizes), buf.view_shapes(lead), strict=True
            )
        }
        if rows is not None:
            index = torch.as_tensor(rows)
            for k, new in source.items():
                full = previous[k].reshape(-1, *self._shapes[k]).clone()
                full[index] = new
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
        return self._fill(next_tensordict, None, None, refresh=self.exact)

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
            f"normal_noise_deg={self.normal_noise_deg}, extras={self.extras}, "
            f"exact={self.exact})"
        )
