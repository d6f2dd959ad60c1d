"""``FinslerTransform``: the FiRL local cost ``F(x, v)`` as a pure-TensorDict TorchRL transform."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from firl_torchrl import keys
from firl_torchrl.geometry.cost import BetaSpec, FinslerCost

__all__ = ["SCALE_KEYS", "FinslerTransform", "auto_reward_coef"]

TASK_REWARD = keys.TASK_REWARD
#: the running state of ``reward_coef="auto"``: the means of |task reward| and of F, and the
#: coefficient in use (scalars)
SCALE_KEYS = ("reward_scale", "cost_scale", "shaping_coef")


def auto_reward_coef(
    reward_scale: torch.Tensor, cost_scale: torch.Tensor, fraction: float
) -> torch.Tensor:
    r"""The shaping coefficient that holds the shaping at a fraction of the task reward's scale.

    .. math::

        c = \rho\, \frac{S_r}{S_F}, \qquad
        S_r = \overline{|r_\text{task}|}, \quad S_F = \overline{F},

    so that the shaping's mean size ``c S_F`` is ``rho`` times the task reward's mean size
    ``S_r`` (``rho = fraction``): a correction to the task, whatever the units of ``F`` and of
    the reward. ``S_r`` and ``S_F`` are running means (any common weighting: an exponential
    moving average's bias correction cancels in the ratio). ``c = 0`` where ``S_F = 0`` (no
    cost to shape). Scalar tensors in, a scalar tensor out; no host read.

    Args:
        reward_scale: ``S_r >= 0``, the running mean of ``|task reward|`` per step.
        cost_scale: ``S_F >= 0``, the running mean of ``F`` per step.
        fraction: ``rho > 0``.

    Examples:
        >>> import torch
        >>> auto_reward_coef(torch.tensor(2.0), torch.tensor(8.0), 0.1)  # 0.1 * 2 / 8
        tensor(0.0250)
        >>> auto_reward_coef(torch.tensor(2.0), torch.tensor(0.0), 0.1)
        tensor(0.)
    """
    safe = torch.where(cost_scale > 0, cost_scale, torch.ones_like(cost_scale))
    return torch.where(cost_scale > 0, fraction * reward_scale / safe, torch.zeros_like(safe))


class FinslerTransform(Transform):
    r"""Writes the Finsler cost ``F(x, v)`` under ``"finsler_cost"`` (``[..., 1]``, float32).

    .. math::

        F(x,v) = w_e \sqrt{\dot q^\top M \dot q} + w_d \beta(x) [u^\top v]_+
                 + w_f \lambda \lVert v_\perp \rVert

    (see :mod:`firl_torchrl.geometry.cost`). The transform reads **only TensorDict keys**,
    so the same object works

    * in a single env, inside or around :class:`~torchrl.envs.SerialEnv` /
      :class:`~torchrl.envs.ParallelEnv` (the physics keys come from
      :class:`~firl_torchrl.transforms.MujocoKinematics` inside each worker, or from an env
      that writes them itself);
    * on a hand-built TensorDict, in :class:`~torchrl.envs.Compose` and in
      ``nn.Sequential`` before a module;
    * appended to a :class:`~torchrl.data.ReplayBuffer`, where it relabels the sampled
      transitions (root and ``"next"``) with its own weights and gives the numbers the online
      computation would give.

    The cost is declared in the observation spec, so it is written at reset and at every step.
    With ``reward_coef > 0`` the transform also shapes the reward,
    ``reward = task_reward - reward_coef * finsler_cost``, and keeps the untouched reward under
    ``"task_reward"``, so relabelling stored data with new weights is exact and idempotent.
    There is no inverse. ``reward_coef="auto"`` needs no per-task weight: the coefficient is
    :func:`auto_reward_coef`, ``shaping_fraction`` times the running mean of ``|task_reward|``
    over the running mean of ``F`` (exponential moving averages with ``scale_decay`` per
    call, over every env of the batch), updated at every call that shapes a reward, so the
    shaping stays that fraction of the task reward's scale as the policy changes. The
    coefficient in use is written under ``"shaping_coef"`` (``[..., 1]``, in the observation
    spec) and the running means are buffers (``reward_scale``, ``cost_scale``,
    ``shaping_coef`` in the ``state_dict``); each worker env holds its own, as TorchRL's
    ``VecNorm`` does without shared statistics.

    Two modes:

    * **physics** (default): the in-keys are the ``("physics", ...)`` keys of
      :mod:`firl_torchrl.keys`. Any of them may be renamed through the ``*_key`` arguments.
      ``mass_matrix_key=None`` uses ``M = I``; ``up_key``, ``normal_key`` or ``heading_key`` set
      to ``None`` use the fixed vectors ``up``, ``normal``, ``heading``.
    * **velocity only**: ``velocity_key="..."`` names one velocity entry of any env; it is
      used both as ``qvel`` and as the body velocity, with ``M = I`` and the fixed ``up``,
      ``normal`` and ``heading`` vectors (whose length must match the velocity's last dim).

    Args:
        w_energy, w_drift, w_friction: non-negative term weights.
        beta: drift scale: a constant, a callable of the step's TensorDict (e.g.
            :class:`~firl_torchrl.geometry.SlopeBeta`) or a key holding it.
        lam: lateral-friction coefficient.
        grade_gain: ``kappa >= 0``: the drift scale becomes ``beta + kappa [g]_+`` with ``g``
            the motion's grade (:func:`~firl_torchrl.geometry.cost.motion_grade`; not
            convex for ``kappa > 0``: steep climbs cost super-linearly, so the cheapest path
            tacks). ``0`` (default): the plain drift. With ``up_key=None`` (the drift on the
            against-gravity ``up = e_z``) it is the lattice's
            :func:`~firl_torchrl.geometry.distance.terrain_finsler_cost` per unit time.
        reward_coef: if positive, subtract ``reward_coef * finsler_cost`` from the reward;
            ``"auto"``: the coefficient of :func:`auto_reward_coef` (see above).
        shaping_fraction: ``rho > 0`` of ``reward_coef="auto"``: the shaping's mean size over
            the task reward's (read only by ``"auto"``).
        scale_decay: the running means' decay per call, in ``[0, 1)``, for ``"auto"``
            (``0.999``: a horizon of about 1,000 env steps).
        scale_state: for ``"auto"``, a TensorDict of the three scalar tensors
            ``reward_scale``, ``cost_scale`` and ``shaping_coef`` to hold the running means in
            (e.g. shared memory that a learner checkpoints and restores, so that a resumed run
            goes on exactly; the recipes' ``graph.make_shaping_stats``); ``None``: buffers of
            this transform's own.
        velocity_key: velocity-only mode (see above).
        qvel_key, mass_matrix_key, body_linvel_key, up_key, normal_key, heading_key: in-keys.
        up, normal, heading: fixed vectors used when the corresponding key is ``None``.
        out_key: where the cost is written.
        reward_key: the reward entry shaped when ``reward_coef > 0``.
        validate: ``"first"`` (default): the full input check (finite velocities, an SPD mass
            matrix of shape ``[..., nv, nv]``) on the first call, then a finiteness check of the
            cost on every call that re-runs the full check when it fails, so a non-finite
            velocity raises a ``ValueError`` naming the key; ``"always"``/``True``: the full
            check on every call; ``"never"``/``False``: none.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl import FinslerTransform
        >>> # velocity-only mode: uphill is +x, climbing at 1 m/s pays the drift term
        >>> t = FinslerTransform(velocity_key="vel", w_drift=2.0, up=(1.0, 0.0, 0.0))
        >>> td = TensorDict({"vel": torch.tensor([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])}, [2])
        >>> t(td)["finsler_cost"].squeeze(-1)
        tensor([3., 1.])
    """

    def __init__(
        self,
        w_energy: float = 1.0,
        w_drift: float = 1.0,
        w_friction: float = 1.0,
        beta: BetaSpec = 1.0,
        lam: float = 1.0,
        *,
        grade_gain: float = 0.0,
        reward_coef: float | str = 0.0,
        shaping_fraction: float = 0.2,
        scale_decay: float = 0.999,
        scale_state: TensorDictBase | None = None,
        velocity_key: NestedKey | None = None,
        qvel_key: NestedKey = keys.QVEL,
        mass_matrix_key: NestedKey | None = keys.MASS_MATRIX,
        body_linvel_key: NestedKey = keys.BODY_LINVEL,
        up_key: NestedKey | None = keys.UP,
        normal_key: NestedKey | None = keys.NORMAL,
        heading_key: NestedKey | None = keys.HEADING,
        up: Sequence[float] | torch.Tensor = (0.0, 0.0, 1.0),
        normal: Sequence[float] | torch.Tensor = (0.0, 0.0, 1.0),
        heading: Sequence[float] | torch.Tensor = (1.0, 0.0, 0.0),
        out_key: NestedKey = keys.FINSLER_COST,
        reward_key: NestedKey = "reward",
        validate: bool | str = "first",
    ) -> None:
        auto = reward_coef == "auto"
        if not auto and not (
            isinstance(reward_coef, (int, float))
            and not isinstance(reward_coef, bool)
            and reward_coef >= 0
        ):
            raise ValueError(
                f"reward_coef must be a non-negative number (reward = task_reward - "
                f"reward_coef * finsler_cost) or 'auto', got reward_coef={reward_coef!r}."
            )
        if auto:
            if not (isinstance(shaping_fraction, (int, float)) and shaping_fraction > 0):
                raise ValueError(
                    "shaping_fraction must be a positive number (the shaping's mean size over "
                    f"the task reward's), got shaping_fraction={shaping_fraction!r}."
                )
            if not (isinstance(scale_decay, (int, float)) and 0 <= scale_decay < 1):
                raise ValueError(
                    f"scale_decay must lie in [0, 1), got scale_decay={scale_decay!r}."
                )
        if velocity_key is not None:
            qvel_key = body_linvel_key = velocity_key
            mass_matrix_key = up_key = normal_key = heading_key = None
        self.qvel_key, self.mass_matrix_key = qvel_key, mass_matrix_key
        self.body_linvel_key, self.up_key = body_linvel_key, up_key
        self.normal_key, self.heading_key = normal_key, heading_key
        self.velocity_key = velocity_key
        in_keys = [
            k
            for k in (qvel_key, mass_matrix_key, body_linvel_key, up_key, normal_key, heading_key)
            if k is not None
        ]
        in_keys = list(dict.fromkeys(in_keys))  # velocity-only mode reads one key
        super().__init__(in_keys=in_keys, out_keys=[out_key])
        self.cost = FinslerCost(
            w_energy, w_drift, w_friction, beta, lam, validate=validate, grade_gain=grade_gain
        )
        self.register_buffer("up_vector", torch.as_tensor(up, dtype=torch.float32))
        self.register_buffer("normal_vector", torch.as_tensor(normal, dtype=torch.float32))
        self.register_buffer("heading_vector", torch.as_tensor(heading, dtype=torch.float32))
        self.auto = auto
        self.reward_coef = "auto" if auto else float(reward_coef)
        self.shaping_fraction, self.scale_decay = float(shaping_fraction), float(scale_decay)
        if auto:  # the running means of |task reward| and of F, and the coefficient in use
            for name in SCALE_KEYS:
                held = torch.zeros(()) if scale_state is None else scale_state.get(name, None)
                if held is None or held.shape != ():
                    raise ValueError(
                        f"scale_state must hold the scalar tensors {list(SCALE_KEYS)}, got "
                        f"{scale_state!r}."
                    )
                self.register_buffer(name, held)  # (the given tensor itself: shared storage)
        elif scale_state is not None:
            raise ValueError(
                "scale_state holds the running means of reward_coef='auto'; got "
                f"reward_coef={reward_coef!r}: pass reward_coef='auto' or no scale_state."
            )
        self.reward_key = reward_key

    @property
    def shapes(self) -> bool:
        """Whether the transform shapes the reward (``reward_coef`` ``"auto"`` or ``> 0``)."""
        return self.auto or self.reward_coef > 0

    def _coef(self, task_reward: torch.Tensor, f: torch.Tensor) -> torch.Tensor | float:
        """The coefficient of this call: fixed, or ``"auto"``'s after updating its means."""
        if not self.auto:
            return self.reward_coef
        d = self.scale_decay
        with torch.no_grad():
            self.reward_scale.mul_(d).add_((1 - d) * task_reward.detach().abs().mean())
            self.cost_scale.mul_(d).add_((1 - d) * f.detach().mean())
            self.shaping_coef.copy_(
                auto_reward_coef(self.reward_scale, self.cost_scale, self.shaping_fraction)
            )
        return self.shaping_coef

    @property
    def out_key(self) -> NestedKey:
        return self.out_keys[0]

    # -- the computation, on one TensorDict level ---------------------------------------
    def _get(self, td: TensorDictBase, key: NestedKey) -> torch.Tensor:
        value = td.get(key, None)
        if value is None:
            if self.velocity_key is not None:
                hint = f"FinslerTransform(velocity_key={self.velocity_key!r}) reads only that key"
            else:
                hint = (
                    "the physics keys are written by firl_torchrl.MujocoKinematics: put it "
                    "before FinslerTransform, inside each worker env; for an env without "
                    "MuJoCo physics use FinslerTransform(velocity_key=<your velocity key>)"
                )
            raise KeyError(
                f"FinslerTransform needs the key {key!r}, missing from the data; {hint}."
            )
        return value

    def _fixed(self, name: str, key: NestedKey | None, td: TensorDictBase) -> torch.Tensor:
        if key is not None:
            return self._get(td, key)
        return getattr(self, name)

    def compute(self, td: TensorDictBase) -> torch.Tensor:
        """``F`` for one TensorDict level, shape ``[*td.batch_size, 1]`` (float32)."""
        qvel = self._get(td, self.qvel_key)
        vel = self._get(td, self.body_linvel_key)
        mass = self._get(td, self.mass_matrix_key) if self.mass_matrix_key is not None else None
        up = self._fixed("up_vector", self.up_key, td)
        normal = self._fixed("normal_vector", self.normal_key, td)
        heading = self._fixed("heading_vector", self.heading_key, td)
        if up.shape[-1] != vel.shape[-1]:
            raise ValueError(
                f"the up/normal/heading vectors have dimension {up.shape[-1]} but the velocity "
                f"{self.body_linvel_key!r} has {vel.shape[-1]}: pass up=, normal=, heading= of "
                "matching length."
            )
        try:
            f = self.cost.forward(qvel, vel, up, normal, heading, mass, state=td)
        except ValueError as err:
            raise ValueError(f"{err} (FinslerTransform in-keys: {self.in_keys})") from None
        return f.to(torch.float32).unsqueeze(-1)

    def _write_cost(self, td: TensorDictBase, shape_reward: bool) -> TensorDictBase:
        f = self.compute(td)
        td.set(self.out_key, f)
        if shape_reward and self.shapes:
            task_reward = td.get(TASK_REWARD, None)
            if task_reward is None:
                task_reward = td.get(self.reward_key, None)
                if task_reward is None:
                    raise KeyError(
                        f"reward_coef={self.reward_coef} shapes {self.reward_key!r}, which is "
                        "missing; set reward_key= or reward_coef=0."
                    )
                td.set(TASK_REWARD, task_reward)
            coef = self._coef(task_reward, f)
            td.set(self.reward_key, task_reward - coef * f.to(task_reward.dtype))
            if self.auto:
                td.set(keys.SHAPING_COEF, self.shaping_coef.expand_as(f).clone())
        return td

    # -- Transform API --------------------------------------------------------------------
    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        # env.step: next_tensordict holds the new observation and the reward of the step.
        has_reward = next_tensordict.get(self.reward_key, None) is not None
        return self._write_cost(next_tensordict, shape_reward=has_reward)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        self._write_cost(tensordict_reset, shape_reward=False)
        if self.shapes:
            # declared in the observation spec, so present (as zeros) at reset too
            spec = self.parent.full_reward_spec[self.reward_key]
            tensordict_reset.set(TASK_REWARD, spec.zero())
        if self.auto:  # the coefficient in use (no update at reset: there is no reward)
            f = tensordict_reset.get(self.out_key)
            tensordict_reset.set(keys.SHAPING_COEF, self.shaping_coef.expand_as(f).clone())
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Compute (or relabel) the cost on stored or hand-built data.

        Both the root level and, when present, the ``"next"`` level are written; the reward,
        which belongs to ``"next"`` in a TorchRL transition, is shaped there when
        ``reward_coef > 0`` (or at the root for a flat TensorDict that holds a reward).
        """
        nxt = tensordict.get("next", None)
        if nxt is not None:
            if all(nxt.get(k, None) is not None for k in self.in_keys):
                self._write_cost(nxt, shape_reward=True)
            if all(tensordict.get(k, None) is not None for k in self.in_keys):
                self._write_cost(tensordict, shape_reward=False)
            return tensordict
        return self._write_cost(tensordict, shape_reward=True)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.out_key] = Unbounded(
            shape=(*observation_spec.shape, 1),
            dtype=torch.float32,
            device=observation_spec.device,
        )
        if self.auto:
            observation_spec[keys.SHAPING_COEF] = Unbounded(
                shape=(*observation_spec.shape, 1),
                dtype=torch.float32,
                device=observation_spec.device,
            )
        if self.shapes:
            parent = self.parent
            reward_spec = parent.full_reward_spec[self.reward_key] if parent is not None else None
            observation_spec[TASK_REWARD] = (
                reward_spec.clone()
                if reward_spec is not None
                else Unbounded(shape=(*observation_spec.shape, 1), device=observation_spec.device)
            )
        return observation_spec

    def __repr__(self) -> str:
        mode = f"velocity_key={self.velocity_key!r}" if self.velocity_key else "physics keys"
        coef = f"reward_coef={self.reward_coef!r}"
        if self.auto:
            coef += f", shaping_fraction={self.shaping_fraction}, scale_decay={self.scale_decay}"
        return f"{type(self).__name__}({self.cost.extra_repr()}, {coef}, {mode})"
