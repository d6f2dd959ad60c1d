r"""The FiRL local cost: an asymmetric Finsler norm of the velocity.

.. math::

    F(x, v) = w_e \sqrt{\dot q^\top M(x) \dot q}
            + w_d\, \beta(x)\, [u(x)^\top v]_+
            + w_f\, \lambda\, \lVert v_\perp \rVert

with ``qdot`` the generalised velocity (MuJoCo ``qvel``), ``M(x)`` the joint-space mass matrix,
``v`` the root-body linear velocity in the world frame, ``u(x)`` the uphill unit vector in the
terrain tangent plane and ``v_perp`` the part of ``v`` in the tangent plane that is lateral to
the heading (shared/DESIGN.md, "The method, in one screen").

Each term is a seminorm or a positive part of a linear form, so for ``t >= 0``

* positive 1-homogeneity: ``F(x, t v) = t F(x, v)``;
* subadditivity: ``F(x, v1 + v2) <= F(x, v1) + F(x, v2)``;
* non-negativity: ``F >= 0``, with ``F(x, v) = 0`` iff ``v = 0`` when ``w_e > 0`` and ``M`` is
  SPD (``v`` is then a function of ``qdot``);
* asymmetry: ``F(x, v) != F(x, -v)`` whenever ``w_d beta (u^T v) != 0``: climbing pays,
  descending does not.

``F`` is therefore an asymmetric (Randers-like) Finsler norm and its path integral a
quasi-metric.

**Grade gain** (``grade_gain = kappa > 0``, off by default). The drift scale may grow with the
grade of the *motion*, ``beta + kappa [g]_+`` with

.. math::

    g(v) = \frac{a^\top v}{\lVert v - (a^\top v)\, a \rVert},

``a = e_z`` the against-gravity direction: the climb rate over the horizontal speed (``+inf``
for a vertical climb, where the drift is then ``inf``; 0 with no climb). ``g`` is
0-homogeneous, so ``F`` stays positively 1-homogeneous and asymmetric, but for ``kappa > 0``
it is **neither subadditive nor convex** in steep uphill directions: two traverses at the
critical grade are cheaper than the direct climb (that is what makes the cheapest path tack;
:mod:`firl_torchrl.geometry.distance` gives the argument and
:func:`~firl_torchrl.geometry.critical_grade`). With ``up = e_z`` the drift is
``(beta + kappa [dz/l]_+) [dz]_+`` per unit time, so ``int F dt`` along a straight edge
travelled at constant velocity is the lattice's
:func:`~firl_torchrl.geometry.distance.terrain_finsler_cost` of the edge (its ``M = I``
energy term; a point of mass 1 on ``z = h`` has ``sqrt(qdot^T M qdot) = ||v||``). All functions are batched over any leading dimensions, differentiable (the
square roots use a zero subgradient at the origin, so gradients stay finite at rest), and
import nothing from TorchRL.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import torch
from torch import nn

from firl_torchrl import keys

__all__ = [
    "energy_cost",
    "drift_cost",
    "motion_grade",
    "friction_cost",
    "finsler_cost",
    "FinslerCost",
    "SlopeBeta",
    "check_mass_matrix",
    "check_finite",
]

Number = float | int
BetaSpec = Number | torch.Tensor | Callable[..., torch.Tensor] | str | tuple


def _safe_sqrt(q: torch.Tensor) -> torch.Tensor:
    """``sqrt(max(q, 0))``; under autograd, with a zero (sub)gradient where ``q <= 0``."""
    if not q.requires_grad:
        return q.clamp_min(0.0).sqrt()
    positive = q > 0
    return torch.where(positive, torch.sqrt(torch.where(positive, q, torch.ones_like(q))), 0.0)


def _norm(x: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over the last dim (torch's gradient at zero is zero)."""
    return torch.linalg.vector_norm(x, dim=-1)


def _dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.linalg.vecdot(a, b)


def check_finite(name: str, value: torch.Tensor) -> None:
    """Raise a ``ValueError`` naming ``name`` when ``value`` holds NaN or inf."""
    if not torch.isfinite(value).all():
        bad = (~torch.isfinite(value)).sum().item()
        raise ValueError(
            f"{name} holds {bad} non-finite entries (NaN or inf). The Finsler cost of a "
            "diverged simulation is undefined: reset the env, or lower the action scale / "
            "timestep that made the physics blow up."
        )


def check_mass_matrix(mass_matrix: torch.Tensor, qvel: torch.Tensor) -> None:
    """Check that ``mass_matrix`` is ``[..., nv, nv]`` matching ``qvel`` and SPD.

    Raises:
        ValueError: naming the parameter, the shape or the failing property, and the fix.
    """
    nv = qvel.shape[-1]
    if mass_matrix.ndim < 2 or mass_matrix.shape[-2:] != (nv, nv):
        raise ValueError(
            f"mass_matrix must have shape [..., {nv}, {nv}] to match qvel of shape "
            f"{tuple(qvel.shape)}, got {tuple(mass_matrix.shape)}. Pass the full joint-space "
            "matrix (mujoco.mj_fullM), not MjData.qM's sparse storage."
        )
    check_finite("mass_matrix", mass_matrix)
    scale = mass_matrix.abs().amax(dim=(-2, -1), keepdim=True).clamp_min(1e-12)
    asym = (mass_matrix - mass_matrix.transpose(-2, -1)).abs() / scale
    if (asym > 1e-4).any():
        raise ValueError(
            "mass_matrix is not symmetric (max relative asymmetry "
            f"{asym.max().item():.3g}); the energy term needs an SPD joint-space mass matrix."
        )
    _, info = torch.linalg.cholesky_ex(mass_matrix.to(torch.float64))
    if (info != 0).any():
        raise ValueError(
            "mass_matrix is not positive definite (Cholesky failed for "
            f"{(info != 0).sum().item()} matrices). The energy term sqrt(v^T M v) needs an "
            "SPD matrix: refresh it at the current state (mj_kinematics, mj_comPos, mj_makeM, "
            "mj_fullM), or pass mass_matrix=None for M = I."
        )


def energy_cost(qvel: torch.Tensor, mass_matrix: torch.Tensor | None = None) -> torch.Tensor:
    r"""Kinetic-energy norm ``sqrt(qdot^T M qdot)``.

    ``sqrt(2 * kinetic energy)``: the Riemannian norm of the generalised velocity under the
    mass-matrix metric, symmetric, positively 1-homogeneous and subadditive (a norm when ``M``
    is SPD).

    Args:
        qvel: ``[..., nv]`` generalised velocity.
        mass_matrix: ``[..., nv, nv]`` SPD joint-space mass matrix, broadcastable against
            ``qvel``'s leading dims; ``None`` means ``M = I`` (Euclidean norm).

    Returns:
        ``[...]`` tensor.

    Examples:
        >>> import torch
        >>> from firl_torchrl.geometry import energy_cost
        >>> energy_cost(torch.tensor([3.0, 4.0]))
        tensor(5.)
        >>> energy_cost(torch.tensor([1.0, 0.0]), torch.diag(torch.tensor([4.0, 1.0])))
        tensor(2.)
    """
    if mass_matrix is None:
        return _norm(qvel)
    # q^T M q as two vecdots (M q, then q . (M q)): cheaper than batched matmuls on small
    # batches, the same numbers
    quad = _dot(qvel, _dot(mass_matrix, qvel.unsqueeze(-2)))
    return _safe_sqrt(quad)


def motion_grade(velocity: torch.Tensor) -> torch.Tensor:
    r"""The climb grade of a motion, ``[v_z]_+ / ||(v_x, v_y)||`` (``a = e_z``, world frame).

    0-homogeneous in ``v``; ``0`` without climb, ``+inf`` for a vertical climb. The grade of
    the grade-gain drift (module docstring) and of the lattice's
    :func:`~firl_torchrl.geometry.distance.terrain_finsler_cost`.

    Examples:
        >>> import torch
        >>> from firl_torchrl.geometry.cost import motion_grade
        >>> motion_grade(torch.tensor([[3.0, 4.0, 2.0], [3.0, 4.0, -2.0], [0.0, 0.0, 1.0]]))
        tensor([0.4000, 0.0000,    inf])
    """
    if velocity.shape[-1] != 3:
        raise ValueError(
            f"the grade of a motion needs a 3-D world-frame velocity (x, y, z up), got a last "
            f"dimension of {velocity.shape[-1]}; use grade_gain=0 for other velocities."
        )
    climb = torch.relu(velocity[..., 2])
    horizontal = _norm(velocity[..., :2])
    safe = torch.where(horizontal > 0, horizontal, torch.ones_like(horizontal))
    return torch.where(horizontal > 0, climb / safe, torch.where(climb > 0, math.inf, 0.0))


def drift_cost(
    velocity: torch.Tensor,
    up: torch.Tensor,
    beta: Number | torch.Tensor = 1.0,
    grade_gain: Number | torch.Tensor = 0.0,
) -> torch.Tensor:
    r"""Uphill drift ``(beta + kappa [g(v)]_+) [u^T v]_+``: only climbing pays.

    With ``grade_gain = kappa = 0``: positively 1-homogeneous and subadditive (the positive
    part of a linear form), and asymmetric: ``drift(-v) = 0`` whenever ``drift(v) > 0``. With
    ``kappa > 0`` the scale grows with the motion's grade :func:`motion_grade`: still
    1-homogeneous and asymmetric, no longer subadditive or convex (module docstring).

    Args:
        velocity: ``[..., d]`` body linear velocity (world frame; ``d = 3`` when
            ``grade_gain > 0``).
        up: ``[..., d]`` uphill direction (unit in the tangent plane, zero on flat ground;
            or the against-gravity ``e_z``, the lattice's drift).
        beta: non-negative scale, a number or a ``[...]`` tensor (state dependent).
        grade_gain: ``kappa >= 0``, extra scale per unit of the motion's grade.

    Returns:
        ``[...]`` tensor.

    Examples:
        >>> import torch
        >>> from firl_torchrl.geometry import drift_cost
        >>> up = torch.tensor([1.0, 0.0, 0.0])
        >>> drift_cost(torch.tensor([2.0, 1.0, 0.0]), up), drift_cost(torch.tensor([-2.0, 1.0, 0.0]), up)
        (tensor(2.), tensor(0.))
        >>> ez = torch.tensor([0.0, 0.0, 1.0])
        >>> drift_cost(torch.tensor([3.0, 0.0, 4.0]), ez, beta=1.0, grade_gain=3.0)  # (1 + 3 * 4/3) * 4
        tensor(20.)
    """
    lin = torch.relu(_dot(velocity, up))
    if _is_zero(grade_gain):
        return _scale(beta, lin)
    scale = beta + grade_gain * motion_grade(velocity)
    return torch.where(lin > 0, scale * lin, torch.zeros_like(lin))


def friction_cost(
    velocity: torch.Tensor,
    heading: torch.Tensor,
    normal: torch.Tensor,
    lam: Number | torch.Tensor = 1.0,
) -> torch.Tensor:
    r"""Lateral-slip cost ``lam * ||v_perp||``.

    ``v_t = v - (n^T v) n`` is the velocity in the terrain tangent plane, ``h`` the heading
    projected into that plane and normalised, and ``v_perp = v_t - (h^T v_t) h`` its lateral
    part. Symmetric seminorm of ``v``: 1-homogeneous and subadditive. In 3-D this equals
    ``|v^T (n x h)| / |n x h|``, which is how it is computed. A heading with no tangential
    part (along the normal) defines no lateral direction: the term is then 0.

    Args:
        velocity: ``[..., 3]`` body linear velocity (world frame).
        heading: ``[..., d]`` body forward direction (any length; projected and normalised).
        normal: ``[..., d]`` terrain **unit** normal.
        lam: non-negative friction coefficient, number or ``[...]`` tensor.

    Returns:
        ``[...]`` tensor.

    Examples:
        >>> import torch
        >>> from firl_torchrl.geometry import friction_cost
        >>> n, h = torch.tensor([0.0, 0.0, 1.0]), torch.tensor([1.0, 0.0, 0.0])
        >>> friction_cost(torch.tensor([5.0, -2.0, 3.0]), h, n)
        tensor(2.)
    """
    if velocity.shape[-1] == 3:
        # l = n x h spans the lateral direction: n x h = n x h_t and |n x h_t| = |h_t| for a
        # unit normal, so |v_perp| = |v . l| / |l| (the fast path: six small tensor ops).
        lateral = torch.linalg.cross(normal, heading)
        length = _norm(lateral)
        slip = _dot(velocity, lateral).abs() / length.clamp_min(1e-12)
    else:
        v_t = velocity - _dot(velocity, normal).unsqueeze(-1) * normal
        h_t = heading - _dot(heading, normal).unsqueeze(-1) * normal
        length = _norm(h_t)
        h_t = h_t / length.clamp_min(1e-12).unsqueeze(-1)
        slip = _norm(v_t - _dot(v_t, h_t).unsqueeze(-1) * h_t) * (length > 1e-12)
    return _scale(lam, slip)


def _check_weight(name: str, value: Number | torch.Tensor) -> None:
    if isinstance(value, torch.Tensor):
        if not torch.isfinite(value).all() or (value < 0).any():
            raise ValueError(
                f"{name} must be finite and non-negative (F must stay a Finsler norm); got "
                f"{value}. Use 0 to switch the term off."
            )
    elif not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ValueError(
            f"{name} must be a finite non-negative number (F must stay a Finsler norm); got "
            f"{name}={value!r}. Use 0 to switch the term off."
        )


def finsler_cost(
    qvel: torch.Tensor,
    body_linvel: torch.Tensor,
    up: torch.Tensor,
    normal: torch.Tensor,
    heading: torch.Tensor,
    mass_matrix: torch.Tensor | None = None,
    *,
    w_energy: Number | torch.Tensor = 1.0,
    w_drift: Number | torch.Tensor = 1.0,
    w_friction: Number | torch.Tensor = 1.0,
    beta: Number | torch.Tensor = 1.0,
    lam: Number | torch.Tensor = 1.0,
    grade_gain: Number | torch.Tensor = 0.0,
    validate: bool = True,
) -> torch.Tensor:
    r"""The weighted Finsler cost ``F(x, v)``.

    ``F = w_energy * energy_cost(qvel, M) + w_drift * drift_cost(v, up, beta, grade_gain)
    + w_friction * friction_cost(v, heading, normal, lam)``.

    Args:
        qvel: ``[..., nv]`` generalised velocity.
        body_linvel: ``[..., 3]`` root-body linear velocity in the world frame.
        up: ``[..., 3]`` uphill unit vector in the tangent plane (zero on flat ground).
        normal: ``[..., 3]`` terrain unit normal.
        heading: ``[..., 3]`` body heading.
        mass_matrix: ``[..., nv, nv]`` SPD mass matrix, or ``None`` for ``M = I``.
        w_energy, w_drift, w_friction: non-negative term weights.
        beta: non-negative drift scale (number or ``[...]`` tensor, may depend on the state).
        lam: non-negative lateral-friction coefficient.
        grade_gain: ``kappa >= 0``: the drift scale is ``beta + kappa [g]_+`` with ``g`` the
            motion's grade (:func:`motion_grade`; not convex for ``kappa > 0``, module
            docstring). ``0`` (default): the plain drift.
        validate: check weights, finiteness and (when given) that ``M`` is SPD and shaped
            ``[..., nv, nv]``; raise a ``ValueError`` naming the parameter otherwise.

    Returns:
        ``[...]`` tensor, the leading (batch) dims.

    Examples:
        >>> import torch
        >>> from firl_torchrl.geometry import finsler_cost
        >>> z, x = torch.tensor([0.0, 0.0, 1.0]), torch.tensor([1.0, 0.0, 0.0])
        >>> v = torch.tensor([1.0, 0.0, 0.0])
        >>> up_cost = finsler_cost(v, v, up=x, normal=z, heading=x)
        >>> down_cost = finsler_cost(-v, -v, up=x, normal=z, heading=x)
        >>> up_cost, down_cost
        (tensor(2.), tensor(1.))
    """
    if validate:
        for name, w in (
            ("w_energy", w_energy),
            ("w_drift", w_drift),
            ("w_friction", w_friction),
            ("beta", beta),
            ("lam", lam),
            ("grade_gain", grade_gain),
        ):
            _check_weight(name, w)
        check_finite("qvel", qvel)
        check_finite("body_linvel", body_linvel)
        if mass_matrix is not None:
            check_mass_matrix(mass_matrix, qvel)
    # terms whose (Python number) weight is zero are skipped, not computed and multiplied by 0
    total = None
    if not _is_zero(w_energy):
        total = _scale(w_energy, energy_cost(qvel, mass_matrix))
    if not (_is_zero(w_drift) or (_is_zero(beta) and _is_zero(grade_gain))):
        if _is_zero(grade_gain):
            term = drift_cost(body_linvel, up, w_drift * beta)
        else:
            term = drift_cost(body_linvel, up, w_drift * beta, w_drift * grade_gain)
        total = term if total is None else total + term
    if not (_is_zero(w_friction) or _is_zero(lam)):
        term = friction_cost(body_linvel, heading, normal, w_friction * lam)
        total = term if total is None else total + term
    if total is None:
        total = torch.zeros(
            body_linvel.shape[:-1], dtype=body_linvel.dtype, device=body_linvel.device
        )
    return total


def _is_zero(w: Number | torch.Tensor) -> bool:
    return isinstance(w, (int, float)) and w == 0


def _scale(w: Number | torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``w * x``, skipping the multiplication for a Python weight of exactly 1."""
    return x if isinstance(w, (int, float)) and w == 1 else w * x


class SlopeBeta:
    r"""A state-dependent drift scale ``beta(x) = base + gain * theta(x)``.

    ``theta = arccos(n^T a)`` is the local slope angle (radians) between the terrain normal
    ``n`` and the against-gravity direction ``a`` (default ``+z``). Steeper ground makes
    climbing dearer. ``beta`` does not depend on the velocity, so ``F`` stays 1-homogeneous.

    Args:
        base: drift scale on flat ground (``>= 0``).
        gain: extra scale per radian of slope (``>= 0``).
        normal_key: where the terrain normal lives in the state mapping.
        against_gravity: the unit vector opposite to gravity.

    Examples:
        >>> import math, torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.geometry import SlopeBeta
        >>> beta = SlopeBeta(base=1.0, gain=2.0)
        >>> n = torch.tensor([math.sin(0.1), 0.0, math.cos(0.1)])
        >>> round(beta(TensorDict({("physics", "normal"): n})).item(), 4)
        1.2
    """

    def __init__(
        self,
        base: float = 1.0,
        gain: float = 1.0,
        normal_key: str | tuple = keys.NORMAL,
        against_gravity: Sequence[float] = (0.0, 0.0, 1.0),
    ) -> None:
        _check_weight("base", base)
        _check_weight("gain", gain)
        self.base, self.gain, self.normal_key = float(base), float(gain), normal_key
        self.against_gravity = tuple(float(a) for a in against_gravity)

    def __call__(self, state: Mapping) -> torch.Tensor:
        n = state[self.normal_key]
        a = torch.as_tensor(self.against_gravity, dtype=n.dtype, device=n.device)
        cos = _dot(n, a).clamp(-1.0, 1.0)
        return self.base + self.gain * torch.arccos(cos)

    def __repr__(self) -> str:
        return f"SlopeBeta(base={self.base}, gain={self.gain}, normal_key={self.normal_key!r})"


def _clear_float_cache(module: FinslerCost, _incompatible_keys) -> None:
    module._floats.clear()


class FinslerCost(nn.Module):
    r"""``nn.Module`` holding the weights of the Finsler cost ``F(x, v)``.

    The weights live in buffers, so they follow ``.to(device)`` and ``state_dict``; the drift
    scale ``beta`` is

    * a non-negative constant,
    * a callable ``beta(state) -> Tensor[...]`` of the step's state mapping (a TensorDict;
      e.g. :class:`SlopeBeta`), or
    * a key (``str`` or tuple) whose entry in the state holds ``beta`` per sample, of shape
      ``[...]`` or ``[..., 1]``.

    Args:
        w_energy, w_drift, w_friction: non-negative term weights.
        beta: drift scale (see above).
        lam: non-negative lateral-friction coefficient.
        grade_gain: ``kappa >= 0``, the drift scale's gain per unit of the motion's grade
            (:func:`finsler_cost`; ``0``: off).
        validate: ``"first"`` (default) checks the weights, the finiteness of the inputs and
            that ``M`` is SPD and shaped ``[..., nv, nv]`` on the first call, then only that the
            output is finite (one reduction), re-running the full diagnosis, which raises an
            error naming the input, whenever it is not; ``"always"`` runs the full check on
            every call; ``"never"`` skips all checks. ``True``/``False`` mean
            ``"always"``/``"never"``.

    Examples:
        >>> import torch
        >>> from firl_torchrl.geometry import FinslerCost
        >>> cost = FinslerCost(w_energy=1.0, w_drift=2.0, w_friction=0.5)
        >>> qvel = torch.randn(8, 6)
        >>> v = torch.randn(8, 3)
        >>> z = torch.tensor([0.0, 0.0, 1.0]).expand(8, 3)
        >>> x = torch.tensor([1.0, 0.0, 0.0]).expand(8, 3)
        >>> cost(qvel, v, up=x, normal=z, heading=x).shape
        torch.Size([8])
    """

    def __init__(
        self,
        w_energy: float = 1.0,
        w_drift: float = 1.0,
        w_friction: float = 1.0,
        beta: BetaSpec = 1.0,
        lam: float = 1.0,
        validate: bool | str = "first",
        *,
        grade_gain: float = 0.0,
    ) -> None:
        super().__init__()
        for name, w in (
            ("w_energy", w_energy),
            ("w_drift", w_drift),
            ("w_friction", w_friction),
            ("lam", lam),
        ):
            _check_weight(name, w)
            self.register_buffer(name, torch.as_tensor(float(w), dtype=torch.float32))
        _check_weight("grade_gain", grade_gain)
        # in the state_dict only when on: checkpoints of grade_gain = 0 keep their keys
        self.register_buffer(
            "grade_gain",
            torch.as_tensor(float(grade_gain), dtype=torch.float32),
            persistent=bool(grade_gain),
        )
        self.beta_fn: Callable[..., torch.Tensor] | None = None
        self.beta_key: str | tuple | None = None
        if callable(beta):
            self.beta_fn = beta
            beta_const = 1.0
        elif isinstance(beta, (str, tuple)):
            self.beta_key = beta
            beta_const = 1.0
        else:
            _check_weight("beta", beta)
            beta_const = float(beta)
        self.register_buffer("beta", torch.as_tensor(beta_const, dtype=torch.float32))
        if validate is True or validate is False:
            validate = "always" if validate else "never"
        if validate not in ("first", "always", "never"):
            raise ValueError(
                f"validate must be 'first', 'always', 'never' or a bool, got {validate!r}."
            )
        self.validate = validate
        self._validated = False
        # Python-float copies of the constant weights for the hot path; refreshed by
        # load_state_dict (the buffers are the source of truth).
        self._floats: dict[str, float] = {}
        self.register_load_state_dict_post_hook(_clear_float_cache)

    @property
    def needs_state(self) -> bool:
        """Whether ``beta`` is read from the state (callable or key)."""
        return self.beta_fn is not None or self.beta_key is not None

    def resolve_beta(self, state: Mapping | None, batch_shape: torch.Size) -> torch.Tensor:
        """The drift scale for this batch, ``[...]`` or a scalar."""
        if not self.needs_state:
            return self.beta
        if state is None:
            raise ValueError(
                "FinslerCost.beta is state dependent (a callable or a key); pass state=<the "
                "step's TensorDict> to forward()."
            )
        if self.beta_fn is not None:
            beta = self.beta_fn(state)
        else:
            try:
                beta = state[self.beta_key]
            except KeyError:
                raise KeyError(
                    f"FinslerCost reads beta from key {self.beta_key!r}, which is missing from "
                    "the state. Write it before this transform or pass a constant beta."
                ) from None
        beta = torch.as_tensor(beta)
        if beta.ndim == len(batch_shape) + 1 and beta.shape[-1] == 1:
            beta = beta.squeeze(-1)
        if self.validate:
            _check_weight("beta", beta)
        return beta

    def forward(
        self,
        qvel: torch.Tensor,
        body_linvel: torch.Tensor,
        up: torch.Tensor,
        normal: torch.Tensor,
        heading: torch.Tensor,
        mass_matrix: torch.Tensor | None = None,
        state: Mapping | None = None,
    ) -> torch.Tensor:
        """``F(x, v)`` of shape ``[...]`` (see :func:`finsler_cost`)."""
        beta = self.resolve_beta(state, body_linvel.shape[:-1])
        args = (qvel, body_linvel, up, normal, heading, mass_matrix)
        full = self.validate == "always" or (self.validate == "first" and not self._validated)
        if full:
            self._diagnose(*args)
            self._validated = True
        # constant weights enter as Python floats: cheaper scalar ops, and zero terms skipped
        w = self._floats
        if not w:
            w.update(
                {
                    k: float(getattr(self, k))
                    for k in ("w_energy", "w_drift", "w_friction", "lam", "beta", "grade_gain")
                }
            )
        f = finsler_cost(
            *args,
            w_energy=w["w_energy"],
            w_drift=w["w_drift"],
            w_friction=w["w_friction"],
            beta=beta if self.needs_state else w["beta"],
            lam=w["lam"],
            grade_gain=w["grade_gain"],
            validate=False,
        )
        if self.validate != "never" and not math.isfinite(float(f.sum())):
            self._diagnose(*args)
            raise ValueError(
                "the Finsler cost is not finite although its inputs are: check the weights and "
                "the state-dependent beta."
            )
        return f

    @staticmethod
    def _diagnose(qvel, body_linvel, up, normal, heading, mass_matrix) -> None:
        check_finite("qvel", qvel)
        check_finite("body_linvel", body_linvel)
        for name, value in (("up", up), ("normal", normal), ("heading", heading)):
            check_finite(name, value)
        if mass_matrix is not None:
            check_mass_matrix(mass_matrix, qvel)

    def extra_repr(self) -> str:
        beta = self.beta_fn or self.beta_key or float(self.beta)
        return (
            f"w_energy={float(self.w_energy)}, w_drift={float(self.w_drift)}, "
            f"w_friction={float(self.w_friction)}, beta={beta!r}, lam={float(self.lam)}"
            + (f", grade_gain={float(self.grade_gain)}" if float(self.grade_gain) else "")
        )
