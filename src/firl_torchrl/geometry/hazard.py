r"""The physical slip hazard: a fall rate from the traction demand of the motion.

A foot or wheel holds on a slope as long as the friction it needs stays inside the friction
ellipse of the contact. The hazard model here prices the same quantities as the Finsler drift
and friction terms (:mod:`firl_torchrl.geometry.cost`): the gradient along the direction of
motion and the lateral slip. Three small pure functions, all batched over leading dimensions,
differentiable where the formula is, and exactly zero on flat ground at rest:

1. :func:`friction_utilisation`, the friction-ellipse use of the contact,

   .. math::

       u = \sqrt{\Big(\frac{d_\parallel}{\mu_\parallel}\Big)^2
                + \Big(\frac{|d_\perp|}{\mu_\perp} + \frac{|v_\perp|}{v_s}\Big)^2},

   where ``d_par`` and ``d_perp`` are the traction demands along and across the heading, per
   unit normal force (a friction coefficient; for gravity on terrain ``h(x, y)`` they are
   ``grad h . e`` and ``grad h . e_perp``, :func:`gravity_traction`), ``mu_par`` and
   ``mu_perp`` the friction coefficients along and across, ``v_perp`` the lateral slip speed
   and ``v_s`` the slip speed that on its own uses the whole lateral budget (``u = 1``).
   ``u < 1``: inside the ellipse, ``u >= 1``: the contact needs more friction than it has.
2. :func:`slip_rate`, the fall rate per unit of exposure (per metre of travel),

   .. math::

       \lambda(u) = \lambda_{\max}\,
           \frac{\sigma((u - 1)/w) - \sigma(-1/w)}{1 - \sigma(-1/w)},

   a logistic step at the ellipse's edge ``u = 1`` of width ``w``, shifted and renormalised so
   that ``lambda(0) = 0`` **exactly** (a plain sigmoid is never zero) and
   ``lambda(u) -> lambda_max`` for ``u -> inf``; monotone increasing in ``u``. For ``w = 0.04``
   the shift is ``sigma(-25) = 1.4e-11``: the plain sigmoid of the exact lattice study
   (shared/studies/seeds-terrain) to that relative precision.
3. :func:`slip_probability`, the probability of at least one slip over a stretch of exposure
   (a Poisson process of rate ``lambda``): ``p = 1 - exp(-sum_k lambda_k ds_k)`` along the
   last dimension, in ``[0, 1]``.

:func:`slip_hazard` chains the three for gravity on terrain.

How the two uses map onto it (one model, the same numbers):

* **Lattice** (:mod:`firl_torchrl.exact.terrain_lattice`): the heading is the direction of
  the move (the robot walks the straight edge), so ``v_perp = 0``; ``d_par, d_perp`` are the
  gravity demands ``grad h . e, grad h . e_perp`` at ``K`` midpoints of the edge and
  ``ds = l / K`` with ``l`` the plan (horizontal) length of the edge in metres. ``p`` is the
  move's fall probability.
* **Continuous env** (next step): per env step of ``dt`` seconds, ``e`` is the body heading
  (unit, horizontal), ``d_par, d_perp`` the gravity demands at the body's position,
  ``v_perp`` the horizontal velocity component across the heading (m/s) and the exposure
  ``ds = |v_plan| dt``, the metres travelled in the step. Then
  ``p_step = slip_probability(slip_rate(u), |v_plan| dt)``. A robot that walks straight along
  its heading (``v_perp = 0``) over an edge of the lattice has the lattice's ``p`` in the
  limit ``dt -> 0``; a robot at rest has ``p = 0`` (no exposure), and on flat ground with no
  side slip ``u = 0`` and ``lambda = 0``.

References: the friction ellipse (friction circle) of tyre and foot contact, e.g. Pacejka,
"Tire and Vehicle Dynamics" (3rd ed., 2012), Sec. 1.3; the competing-risk / Poisson hazard
``p = 1 - exp(-int lambda)``, e.g. Kalbfleisch & Prentice, "The Statistical Analysis of
Failure Time Data" (2002), Ch. 1. The model and its parameters are the exact lattice study's
(shared/studies/seeds-terrain/README.md).
"""

from __future__ import annotations

import math
from numbers import Number

import torch

__all__ = [
    "friction_utilisation",
    "gravity_traction",
    "slip_hazard",
    "slip_probability",
    "slip_rate",
]


def _positive(name: str, value: Number | torch.Tensor, fix: str) -> None:
    """``value`` must be finite and > 0 (a number or a tensor)."""
    if isinstance(value, torch.Tensor):
        ok = bool(torch.isfinite(value).all() and (value > 0).all())
        shown = value.min().item() if value.numel() else value
    else:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a positive number, got {name}={value!r}.") from None
        ok = math.isfinite(v) and v > 0
        shown = value
    if not ok:
        raise ValueError(f"{name} must be finite and > 0, got {name}={shown!r}; {fix}")


def _nonneg(name: str, value: Number | torch.Tensor, fix: str) -> None:
    """``value`` must be finite and >= 0 (a number or a tensor)."""
    if isinstance(value, torch.Tensor):
        ok = bool(torch.isfinite(value).all() and (value >= 0).all())
        shown = value.min().item() if value.numel() else value
    else:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(
                f"{name} must be a non-negative number, got {name}={value!r}."
            ) from None
        ok = math.isfinite(v) and v >= 0
        shown = value
    if not ok:
        raise ValueError(f"{name} must be finite and >= 0, got {name}={shown!r}; {fix}")


def _safe_hypot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``sqrt(a^2 + b^2)`` with gradient 0 (not NaN) at ``a = b = 0``."""
    q = a * a + b * b
    pos = q > 0
    return torch.where(pos, torch.sqrt(torch.where(pos, q, torch.ones_like(q))), 0.0 * q)


def _as_tensor(x: Number | torch.Tensor, like: torch.Tensor | None = None) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x
    dtype = like.dtype if like is not None and like.dtype.is_floating_point else None
    return torch.as_tensor(x, dtype=dtype or torch.get_default_dtype())


def gravity_traction(
    grad: torch.Tensor, heading: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Gravity's traction demand along and across a heading on terrain ``h(x, y)``.

    ``d_par = grad h . e`` and ``d_perp = grad h . e_perp`` with ``e = heading / |heading|``
    and ``e_perp = (-e_y, e_x)`` (``e`` turned 90 deg to the left): the components of the
    tangential gravity force per unit normal force, in the heading's frame (``|grad h|`` is
    ``tan`` of the slope angle). ``d_par > 0`` when the heading climbs.

    Args:
        grad: ``[..., 2]`` horizontal gradient ``(dh/dx, dh/dy)`` (a grade, m/m).
        heading: ``[..., 2]`` horizontal heading (any non-zero length; it is normalised).

    Returns:
        ``(d_par [...], d_perp [...])``.

    Examples:
        >>> import torch
        >>> from firl_torchrl.geometry.hazard import gravity_traction
        >>> grad = torch.tensor([0.0, 0.4])  # 0.4 grade, uphill along +y
        >>> gravity_traction(grad, torch.tensor([0.0, 1.0]))  # straight up
        (tensor(0.4000), tensor(0.))
        >>> gravity_traction(grad, torch.tensor([1.0, 0.0]))  # along the contour
        (tensor(0.), tensor(0.4000))
    """
    if grad.shape[-1:] != (2,) or heading.shape[-1:] != (2,):
        raise ValueError(
            f"grad and heading must have a last dimension of 2 (horizontal x, y), got shapes "
            f"{tuple(grad.shape)} and {tuple(heading.shape)}."
        )
    n = _safe_hypot(heading[..., 0], heading[..., 1])
    if (n == 0).any():
        raise ValueError(
            "heading holds zero vectors; pass the body heading (a robot at rest still has one), "
            "not its velocity."
        )
    ex, ey = heading[..., 0] / n, heading[..., 1] / n
    gx, gy = grad[..., 0], grad[..., 1]
    return gx * ex + gy * ey, -gx * ey + gy * ex


def friction_utilisation(
    along: torch.Tensor,
    lateral: torch.Tensor,
    mu_along: Number | torch.Tensor = 0.62,
    mu_lateral: Number | torch.Tensor = 0.62,
    lateral_speed: torch.Tensor | None = None,
    slip_speed: Number | torch.Tensor = 1.0,
) -> torch.Tensor:
    r"""Friction-ellipse use ``u = sqrt((d_par/mu_par)^2 + (|d_perp|/mu_perp + |v_perp|/v_s)^2)``.

    ``u = 0`` exactly when every demand is zero (flat ground, no side slip); ``u`` grows with
    ``|d_par|`` (uphill and downhill need traction alike), with ``|d_perp|`` and with the
    lateral slip speed ``|v_perp|``. Gradients are finite everywhere (0 at ``u = 0``).

    Args:
        along: ``[...]`` traction demand along the heading, per unit normal force
            (:func:`gravity_traction`).
        lateral: ``[...]`` traction demand across the heading.
        mu_along, mu_lateral: friction coefficients ``> 0`` along / across (numbers or
            broadcastable tensors).
        lateral_speed: ``[...]`` lateral slip speed ``v_perp`` (m/s), or ``None`` (``0``: the
            lattice, where the heading is the motion).
        slip_speed: ``v_s > 0`` (m/s), the slip speed that alone gives ``u = 1``.

    Returns:
        ``[...]`` tensor ``u >= 0`` (broadcast of the inputs).

    Examples:
        >>> import torch
        >>> from firl_torchrl.geometry.hazard import friction_utilisation
        >>> friction_utilisation(torch.tensor(0.0), torch.tensor(0.0))
        tensor(0.)
        >>> friction_utilisation(torch.tensor(0.62), torch.tensor(0.0))  # at the edge
        tensor(1.)
        >>> friction_utilisation(torch.tensor(0.0), torch.tensor(0.0), lateral_speed=torch.tensor(0.5))
        tensor(0.5000)
    """
    fix = "friction coefficients of real contacts lie around 0.3-1.2 (e.g. 0.62)."
    _positive("mu_along", mu_along, fix)
    _positive("mu_lateral", mu_lateral, fix)
    along, lateral = _as_tensor(along), _as_tensor(lateral)
    a = along / mu_along
    lat = lateral.abs() / mu_lateral
    if lateral_speed is not None:
        _positive("slip_speed", slip_speed, "use the slip speed that alone saturates, e.g. 1.0.")
        lat = lat + _as_tensor(lateral_speed, along).abs() / slip_speed
    a, lat = torch.broadcast_tensors(a, lat)
    return _safe_hypot(a, lat)


def slip_rate(
    u: torch.Tensor,
    lam_max: Number | torch.Tensor = 0.02,
    width: Number | torch.Tensor = 0.04,
) -> torch.Tensor:
    r"""Fall rate per unit exposure ``lam_max (sigma((u-1)/w) - sigma(-1/w)) / (1 - sigma(-1/w))``.

    ``lambda(0) = 0`` exactly, monotone increasing in ``u``, ``lambda(1) ~ lam_max / 2``
    (the ellipse's edge), ``lambda -> lam_max`` as ``u -> inf``; smooth in ``u``.

    Args:
        u: ``[...]`` friction utilisation ``>= 0`` (:func:`friction_utilisation`).
        lam_max: ``>= 0``, the saturated rate (falls per metre on the lattice and in the
            continuous env, where the exposure is the distance travelled).
        width: ``w > 0``, the width of the step at ``u = 1`` (smaller: sharper).

    Returns:
        ``[...]`` tensor in ``[0, lam_max]``.

    Examples:
        >>> import torch
        >>> from firl_torchrl.geometry.hazard import slip_rate
        >>> slip_rate(torch.tensor([0.0, 1.0, 2.0]), lam_max=0.02, width=0.04)
        tensor([0.0000, 0.0100, 0.0200])
    """
    _nonneg("lam_max", lam_max, "it is a rate (falls per metre); use 0 to switch slips off.")
    _positive("width", width, "use the width of the step at the ellipse's edge, e.g. 0.04.")
    u = _as_tensor(u)
    if (u < 0).any():
        raise ValueError(
            f"u must be >= 0 (a friction utilisation), got min u={u.min().item()!r}; compute it "
            "with friction_utilisation."
        )
    w = _as_tensor(width, u)
    s0 = torch.sigmoid(-1.0 / w)
    return lam_max * (torch.sigmoid((u - 1.0) / w) - s0) / (1.0 - s0)


def slip_probability(
    rate: torch.Tensor, exposure: Number | torch.Tensor, dim: int | None = -1
) -> torch.Tensor:
    r"""Probability of a slip over a stretch: ``p = 1 - exp(-sum_k rate_k exposure_k)``.

    Args:
        rate: ``[..., K]`` rates at ``K`` points of the stretch (:func:`slip_rate`), ``>= 0``.
        exposure: the exposure each point stands for, ``>= 0``: a number or a tensor
            broadcastable to ``rate`` (on the lattice ``l / K`` metres; in the continuous env
            ``|v_plan| dt`` metres with ``K = 1`` or ``dim=None``).
        dim: the dimension to integrate over, or ``None`` for a pointwise ``1 - exp(-rate
            exposure)`` (one env step).

    Returns:
        ``[...]`` tensor in ``[0, 1]`` (``rate`` without ``dim``).

    Examples:
        >>> import torch
        >>> from firl_torchrl.geometry.hazard import slip_probability
        >>> round(slip_probability(torch.full((4,), 0.02), 0.25).item(), 6)  # 1 - exp(-0.02)
        0.019801
        >>> slip_probability(torch.tensor(0.02), 0.0, dim=None)  # at rest
        tensor(0.)
    """
    rate = _as_tensor(rate)
    if not torch.isfinite(rate).all() or (rate < 0).any():
        raise ValueError(
            f"rate must be finite and >= 0 (falls per unit exposure), got min "
            f"{rate.min().item()!r}; compute it with slip_rate."
        )
    _nonneg(
        "exposure",
        exposure,
        "pass the distance travelled (metres, |v| dt for a time step dt >= 0).",
    )
    x = rate * exposure
    if dim is not None:
        x = x.sum(dim)
    return -torch.expm1(-x)


def slip_hazard(
    grad: torch.Tensor,
    heading: torch.Tensor,
    exposure: Number | torch.Tensor,
    *,
    mu_along: Number | torch.Tensor = 0.62,
    mu_lateral: Number | torch.Tensor = 0.62,
    lam_max: Number | torch.Tensor = 0.02,
    width: Number | torch.Tensor = 0.04,
    lateral_speed: torch.Tensor | None = None,
    slip_speed: Number | torch.Tensor = 1.0,
    dim: int | None = -1,
) -> torch.Tensor:
    r"""Slip probability of a stretch on terrain: the three steps of the module, chained.

    ``p = slip_probability(slip_rate(friction_utilisation(*gravity_traction(grad, heading),
    ..., lateral_speed)), exposure, dim)``; see the module docstring for the lattice and the
    continuous-env mappings.

    Args:
        grad: ``[..., K, 2]`` terrain gradient at ``K`` points (``[..., 2]`` with ``dim=None``).
        heading: ``[..., K, 2]`` (or broadcastable) heading at those points.
        exposure: metres each point stands for (``>= 0``).
        mu_along, mu_lateral, lam_max, width, lateral_speed, slip_speed: as in
            :func:`friction_utilisation` and :func:`slip_rate`.
        dim: the points' dimension of the result of :func:`gravity_traction` (``-1``), or
            ``None`` (one point per entry).

    Returns:
        ``[...]`` probabilities in ``[0, 1]``.

    Examples:
        >>> import torch
        >>> from firl_torchrl.geometry.hazard import slip_hazard
        >>> up = torch.tensor([0.0, 1.0])
        >>> slip_hazard(torch.zeros(2), up, 1.0, dim=None)  # flat ground
        tensor(0.)
        >>> p = slip_hazard(torch.tensor([0.0, 0.9]), up, 1.0, dim=None)  # 0.9 grade, u = 1.45
        >>> round(p.item(), 4)
        0.0198
    """
    along, lateral = gravity_traction(grad, heading)
    u = friction_utilisation(along, lateral, mu_along, mu_lateral, lateral_speed, slip_speed)
    return slip_probability(slip_rate(u, lam_max, width), exposure, dim)
