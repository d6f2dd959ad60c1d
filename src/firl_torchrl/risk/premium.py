r"""The nested-CVaR risk premium: ``kappa(x, a) = CVaR_alpha[y | x, a] - E[y | x, a] <= 0``.

For a policy ``pi`` the nested value (mean over the policy's own action, lower-tail CVaR over
the transition) satisfies

.. math::

    V(x) = \mathbb E_{a \sim \pi}\, \mathrm{CVaR}_\alpha[\, y \mid x, a \,]
         = \mathbb E_{a \sim \pi}\big[\, \mathbb E[y \mid x, a] + \kappa(x, a) \,\big],
    \qquad y = r + \gamma (1 - \mathrm{terminated}) V(x'),

so ``V`` is the ordinary (risk-neutral) value of the same MDP with the reward
``r~ = r + kappa(x, a)``, where ``kappa`` depends on ``V`` (a fixed point). Greedy improvement on
``r~`` is ``argmax_a CVaR_alpha[y | x, a]``: risk-averse policy iteration. This module holds the
pure mathematics: the closed-form premium of a two-point law (:func:`two_point_kappa`, what a
termination-event head estimates). The exact premium of a tabular model and policy iteration
on ``r + kappa`` are ground truth: :mod:`firl_torchrl.exact.premium`.
"""

from __future__ import annotations

import torch

from firl_torchrl._deprecated import moved
from firl_torchrl.risk.cvar import check_alpha

__all__ = [
    "two_point_cvar",
    "two_point_kappa",
]


def _check_prob(p: torch.Tensor, name: str = "p", values: bool = True) -> None:
    """Raise unless ``p`` is a floating-point tensor with (when ``values``) every entry in
    ``[0, 1]``; the range check reads the tensor on the host (a device sync)."""
    if not torch.is_tensor(p) or not p.is_floating_point():
        raise ValueError(f"{name} must be a floating-point tensor of probabilities, got {p!r}.")
    if values and not bool(((p >= 0) & (p <= 1)).all()):
        raise ValueError(
            f"{name} must lie in [0, 1] (a probability), got values in "
            f"[{float(p.min()):.6g}, {float(p.max()):.6g}]; pass sigmoid(logit)."
        )


def two_point_kappa(
    p: torch.Tensor,
    y_event: torch.Tensor,
    y_other: torch.Tensor,
    alpha: float,
    *,
    check: bool = True,
) -> torch.Tensor:
    r"""Closed-form risk premium of a two-point law (lower tail; returns).

    ``y = y_event`` with probability ``p``, ``y_other`` with probability ``1 - p``. With
    ``lo = min(y_event, y_other)``, ``hi = max(...)`` and ``w`` the mass of the lower atom
    (``p`` when ``y_event <= y_other``, else ``1 - p``):

    .. math::

        \kappa = \mathrm{CVaR}_\alpha[y] - \mathbb E[y]
               = -(\mathrm{hi} - \mathrm{lo})\, \min\!\big(w\,(\tfrac1\alpha - 1),\ 1 - w\big)
               \;\le 0 .

    (``w <= alpha``: the tail holds the whole lower atom plus ``alpha - w`` of the upper one,
    ``CVaR = hi - (w/alpha)(hi - lo)``; ``w > alpha``: the tail lies in the lower atom,
    ``CVaR = lo``; the two branches meet at ``w = alpha``.) ``kappa = 0`` when ``p`` is 0 or 1,
    when the atoms tie, and at ``alpha = 1``: the premium vanishes exactly where ``y`` is a
    point mass, whatever the atoms' values. Broadcasts over all arguments; differentiable
    (not needed by the estimator, which uses it without gradients).

    Args:
        p: probability of the event (e.g. a fall), in ``[0, 1]``.
        y_event, y_other: the one-step target in each branch.
        alpha: CVaR level in ``(0, 1]``.
        check: check that every ``p`` lies in ``[0, 1]`` (a read of ``p`` on the host, which
            stalls a GPU). ``False`` skips the range check, for a caller whose ``p`` is a
            probability by construction (the estimator passes ``sigmoid(logit)``); the type
            check stays.

    Examples:
        >>> import torch
        >>> from firl_torchrl.risk.premium import two_point_kappa
        >>> # 5% slip to 0, else +10, alpha 0.1: CVaR = (0.05*0 + 0.05*10)/0.1 = 5, mean 9.5
        >>> two_point_kappa(torch.tensor(0.05), torch.tensor(0.0), torch.tensor(10.0), 0.1)
        tensor(-4.5000)
        >>> two_point_kappa(torch.tensor(0.0), torch.tensor(-100.0), torch.tensor(10.0), 0.1)
        tensor(0.)
    """
    a = check_alpha(alpha)
    _check_prob(p, values=check)
    lo_is_event = y_event <= y_other
    w = torch.where(lo_is_event, p, 1.0 - p)
    gap = (y_event - y_other).abs()
    return -gap * torch.minimum(w * (1.0 / a - 1.0), 1.0 - w) + 0.0  # (+0: no -0.0)


def two_point_cvar(
    p: torch.Tensor, y_event: torch.Tensor, y_other: torch.Tensor, alpha: float
) -> torch.Tensor:
    r"""Lower-tail ``CVaR_alpha`` of the two-point law of :func:`two_point_kappa`:
    ``E[y] + kappa = p y_event + (1 - p) y_other + kappa``."""
    mean = p * y_event + (1.0 - p) * y_other
    return mean + two_point_kappa(p, y_event, y_other, alpha)


# the tabular premium moved to firl_torchrl.exact.premium (one release of the old path)
__getattr__ = moved(
    __name__,
    {
        name: "firl_torchrl.exact.premium"
        for name in (
            "premium_policy_evaluation",
            "premium_policy_iteration",
            "tabular_kappa",
            "tabular_one_step",
        )
    },
)
