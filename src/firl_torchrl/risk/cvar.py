"""Conditional value at risk (CVaR) of discrete distributions: samples, quantiles, atoms.

One helper owns the sign convention of the whole library (shared/DESIGN.md): a *cost* is
non-negative and its worst tail is the **upper** tail; a *return* has its worst tail in the
**lower** tail, and ``cvar(x, a, "upper") == -cvar(-x, a, "lower")``.
"""

from __future__ import annotations

import functools
import math
from typing import Literal

import torch

Tail = Literal["upper", "lower"]

__all__ = ["Tail", "cvar", "check_alpha", "equal_mass_cvar", "rockafellar_uryasev"]


def check_alpha(alpha: float | torch.Tensor, name: str = "alpha") -> float:
    """Validate a CVaR level and return it as a Python float.

    Raises:
        ValueError: when ``alpha`` is not a finite number in ``(0, 1]``. Nothing is clamped.
    """
    if isinstance(alpha, torch.Tensor):
        if alpha.numel() != 1:
            raise ValueError(
                f"{name} must be a scalar in (0, 1], got a tensor of shape {tuple(alpha.shape)}."
            )
        alpha = alpha.item()
    try:
        value = float(alpha)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in (0, 1], got {alpha!r}.") from None
    if not math.isfinite(value) or not (0.0 < value <= 1.0):
        raise ValueError(
            f"{name} must lie in (0, 1] (the fraction of the distribution kept in the tail; "
            f"{name}=1 is the mean), got {name}={alpha!r}."
        )
    return value


@functools.lru_cache(maxsize=64)
def _equal_mass_tail(k: int, alpha: float, dtype: torch.dtype, device: torch.device):
    """The masses ``min(1/K, [alpha - i/K]_+)`` of the ``n = ceil(alpha K)`` worst of ``K``
    equal atoms, worst first (cached; read-only by convention)."""
    n = min(k, math.ceil(alpha * k))
    return torch.tensor(
        [min(1.0 / k, max(alpha - i / k, 0.0)) for i in range(n)], dtype=dtype, device=device
    )


def equal_mass_cvar(values: torch.Tensor, alpha: float, tail: Tail, dim: int) -> torch.Tensor:
    """:func:`cvar` of equal-mass ``values`` along ``dim``, without input validation: the
    kernel for callers that validated ``alpha`` and ``tail`` once (a loss's constructor)."""
    take = _equal_mass_tail(values.shape[dim], alpha, values.dtype, values.device)
    worst = torch.topk(values, len(take), dim=dim, largest=(tail == "upper")).values
    shape = [1] * values.ndim
    shape[dim] = len(take)
    return (take.reshape(shape) * worst).sum(dim) / alpha


def cvar(
    values: torch.Tensor,
    alpha: float | torch.Tensor,
    tail: Tail = "upper",
    dim: int = -1,
    weights: torch.Tensor | None = None,
) -> torch.Tensor:
    r"""Exact CVaR of a discrete distribution along ``dim``.

    The distribution puts mass ``w_i`` on atom ``x_i`` (``w_i = 1/K`` when ``weights`` is
    ``None``: K samples, or the K quantiles of a piecewise-constant quantile function such as
    a quantile critic's output). With atoms sorted from worst to best,
    ``x_(1) >= x_(2) >= ...`` for ``tail="upper"``,

    .. math::

        \mathrm{CVaR}_\alpha = \frac{1}{\alpha} \sum_i x_{(i)}
            \min\big(w_{(i)},\ [\alpha - \textstyle\sum_{j<i} w_{(j)}]_+\big),

    i.e. the mean of the worst ``alpha``-fraction of the probability mass (Rockafellar &
    Uryasev 2002; Acerbi & Tasche 2002). A fractional atom is split exactly, so
    ``alpha * K`` need not be an integer. ``alpha=1`` gives the mean. The atoms are sorted
    inside, so crossing quantiles are handled. The result is differentiable in ``values``
    (and in ``weights``).

    Args:
        values: tensor ``[..., K, ...]`` of atoms (samples or quantiles) along ``dim``.
        alpha: tail fraction in ``(0, 1]``.
        tail: ``"upper"`` (worst = large, costs) or ``"lower"`` (worst = small, returns).
            ``cvar(x, a, "upper") == -cvar(-x, a, "lower")``.
        dim: the atom dimension, reduced away.
        weights: optional probabilities broadcastable to ``values``; non-negative, summing to
            one along ``dim``.

    Returns:
        tensor with ``dim`` removed.

    Examples:
        >>> import torch
        >>> from firl_torchrl.risk import cvar
        >>> x = torch.tensor([1.0, 2.0, 3.0, 4.0])
        >>> cvar(x, 0.5)  # mean of the two largest
        tensor(3.5000)
        >>> cvar(x, 0.5, tail="lower")
        tensor(1.5000)
        >>> cvar(x, 0.375)  # 0.25 of mass at 4, 0.125 at 3
        tensor(3.6667)
    """
    a = check_alpha(alpha)
    if tail not in ("upper", "lower"):
        raise ValueError(f"tail must be 'upper' (costs) or 'lower' (returns), got tail={tail!r}.")
    if not isinstance(values, torch.Tensor):
        raise TypeError(f"values must be a torch.Tensor, got {type(values).__name__}.")
    if values.ndim == 0:
        raise ValueError("values must have at least one dimension holding the atoms.")
    if not values.is_floating_point():
        values = values.float()
    if weights is not None:
        weights = torch.broadcast_to(weights.to(values.dtype), values.shape)
        if (weights < 0).any():
            raise ValueError("weights must be non-negative probabilities.")
        total = weights.sum(dim)
        if not torch.allclose(total, torch.ones_like(total), atol=1e-5):
            raise ValueError(
                f"weights must sum to 1 along dim={dim}; got sums in "
                f"[{total.min().item():.6g}, {total.max().item():.6g}]. Normalise them first."
            )
    if weights is None:
        # equal masses 1/K: only the n = ceil(alpha K) worst atoms carry weight, so a top-n
        # selection replaces the full sort and the weights are known in advance
        return equal_mass_cvar(values, a, tail, dim)
    sorted_vals, order = torch.sort(values, dim=dim, descending=(tail == "upper"))
    w = torch.gather(weights, dim, order)
    mass_before = torch.cumsum(w, dim=dim) - w
    take = torch.minimum(w, (a - mass_before).clamp_min(0.0))
    return (take * sorted_vals).sum(dim) / a


def rockafellar_uryasev(
    samples: torch.Tensor,
    var: torch.Tensor,
    alpha: float,
    tail: Tail = "lower",
) -> torch.Tensor:
    r"""The Rockafellar-Uryasev CVaR integrand: an unbiased one-sample CVaR at the true VaR.

    .. math::

        \text{lower (returns):}\quad g(y, q) = q + \frac{\min(y - q, 0)}{\alpha},
        \qquad
        \text{upper (costs):}\quad g(y, q) = q + \frac{\max(y - q, 0)}{\alpha}.

    Rockafellar & Uryasev (2000, 2002): ``CVaR_alpha(Y) = max_q E[g(Y, q)]`` (lower tail;
    ``min_q`` for the upper tail), attained at ``q = VaR_alpha(Y)``; so ``E[g(Y, VaR)] =
    CVaR_alpha(Y)`` exactly, and an error ``e`` in ``q`` changes ``E[g]`` only to second
    order where ``Y`` has a density. As a regression target (a scalar critic trained by
    least squares on ``g``) it learns ``CVaR_alpha`` without resolving the tail with atoms:
    a 1% event counts with weight ``1/alpha`` in every sample that hits it. As a policy
    gradient weight, ``E[grad log p(Y) (g(Y, VaR) - CVaR)] = grad CVaR_alpha`` (Tamar, Glassner
    & Mannor 2015, "Optimizing the CVaR via sampling"). ``alpha = 1`` gives ``min(y, q)``,
    which is ``y`` at ``q = VaR_1 = max Y`` (the mean needs no VaR: use ``y``).

    Args:
        samples: ``y``, any shape.
        var: ``q`` (an estimate of ``VaR_alpha``), broadcastable to ``samples``.
        alpha: level in ``(0, 1]``.
        tail: ``"lower"`` (default; returns) or ``"upper"`` (costs);
            ``g_upper(y, q) == -g_lower(-y, -q)``.

    Returns:
        ``g``, the broadcast shape of ``samples`` and ``var``.

    Examples:
        >>> import torch
        >>> from firl_torchrl.risk import rockafellar_uryasev
        >>> y = torch.tensor([0.0, 10.0])  # a fall (0) and a success (10)
        >>> rockafellar_uryasev(y, torch.tensor(10.0), alpha=0.1)
        tensor([-90.,  10.])
        >>> # with P(fall) = 0.01 the mean of g is 0.01 * -90 + 0.99 * 10 = 9 = CVaR_0.1
    """
    a = check_alpha(alpha)
    if tail == "lower":
        return var + (samples - var).clamp_max(0.0) / a
    if tail == "upper":
        return var + (samples - var).clamp_min(0.0) / a
    raise ValueError(f"tail must be 'upper' (costs) or 'lower' (returns), got tail={tail!r}.")
