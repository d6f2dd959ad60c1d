r"""The one-step nested (time-consistent) CVaR actor-critic: its targets and advantage.

:func:`nested_cvar_advantage` is the pure function; its estimator is
:class:`~firl_torchrl.objectives.NestedCVaR` (:mod:`firl_torchrl.objectives.value`). The
recipes' ``method=firl_nested`` and ``method=dist_ppo`` train with it (with
:class:`~firl_torchrl.objectives.FiRLNestedLoss`); ``method=firl`` is the risk-premium learner of
:mod:`firl_torchrl.objectives.premium`.

The nested CVaR of DESIGN.md, in reward form (the worst tail of a return is its lower tail):

.. math::

    V_\alpha(x) = \mathrm{CVaR}_\alpha\big[\, y \,\big], \qquad
    y = r + \gamma\, (1 - \mathrm{terminated})\, V_\alpha(x'),

where the CVaR is over this step's randomness (the action ``a ~ pi(.|x)`` and the transition
``x' ~ P(.|x, a)``). For a fixed policy it is the fixed point of the policy's nested operator,
and its greedy improvement is the operator ``(TV)(x) = min_u { c(x,u) + gamma
CVaR_alpha[V(X')] }`` of :class:`~firl_torchrl.exact.CVaRBellmanOperator`
(:func:`~firl_torchrl.exact.value_iteration` computes it exactly on a tabular model).

Three choices make a learned critic and actor optimise exactly that:

1. **Scalar bootstrap.** Every sample of the critic's target is the one-step ``y`` above, built
   on the next state's *scalar* risk value ``V_alpha(x')``. (The atom-wise target ``r + gamma
   Z_i(x')`` of :class:`~firl_torchrl.objectives.CVaRGAE` learns the distribution of the
   *return* instead, a different, time-inconsistent objective.)
2. **The tail is resolved where CVaR reads it.** The critic
   (:func:`~firl_torchrl.modules.make_nested_cvar_critic`) has ``K`` atoms at the tail levels
   ``alpha i / K`` (:func:`~firl_torchrl.risk.tail_quantile_levels`; the last one is
   ``VaR_alpha``) and a scalar head ``V_alpha`` regressed by least squares onto the
   Rockafellar-Uryasev target ``g = q_alpha(x) + min(y - q_alpha(x), 0) / alpha``
   (:func:`~firl_torchrl.risk.rockafellar_uryasev`). ``E[g] = CVaR_alpha(y)`` whatever the
   tail mass: a 1%-per-step hazard counts with weight ``1/alpha`` in the samples that hit
   it, at any ``K`` (atoms alone would need ``K > 1/(2 * 0.01)`` midpoint levels).
3. **The actor scores this step's randomness by CVaR.** The advantage is the one-step
   Rockafellar-Uryasev advantage ``A_t = g_t - V_alpha(x_t)``, whose policy gradient
   ``E[grad log pi(a|x) A]`` is the gradient of ``CVaR_alpha(y)`` (Tamar, Glassner & Mannor
   2015), not the gradient of its mean.

**What each setting optimises.** ``alpha=1``: ``g = y``, this is TD(0) actor-critic on the
mean (the quantile atoms then sit at the midpoint levels and are only a diagnostic). There is
no lambda: mixing realised rewards of later steps into the target (TD(lambda), GAE, n-step
returns) replaces the nested CVaR of those steps by their mean, and the objective drifts
towards the static, time-inconsistent CVaR of the return (``lambda -> 1``) or the mean. To
learn over long horizons within a small budget, shorten the horizon in decisions instead: a
coarser control step keeps the nested objective of the coarser MDP exactly (an action repeat
must stop at each env's own termination; TorchRL's ``FrameSkipTransform`` steps a batched env
on past it). The recipes keep the task's step and the PPO loop's once-per-epoch
targets (``docs/recipes.md``).

**The policy's own noise counts as risk.** With a state-only critic the CVaR is over
``a ~ pi`` too: it penalises exploration that occasionally picks a bad action (without an
entropy bonus, ``entropy_coeff > 0``, the policy collapses early to a deterministic one), and
the advantage is the same ``q - V`` for every action outside the worst ``alpha`` tail, so the
actor cannot prefer a better action it rarely takes. An action-conditioned critic
(:class:`~firl_torchrl.modules.NestedCVaRQCritic`) reads the VaR atom of ``y`` given the action
instead (``docs/risk.md``).
"""

from __future__ import annotations

import torch

from firl_torchrl._deprecated import moved
from firl_torchrl.risk.cvar import Tail

__all__ = ["nested_cvar_advantage"]

# the estimator moved to firl_torchrl.objectives.value (one release of the old path)
__getattr__ = moved(__name__, {"NestedCVaR": "firl_torchrl.objectives.value"})


def nested_cvar_advantage(
    reward: torch.Tensor,
    terminated: torch.Tensor,
    value: torch.Tensor,
    var: torch.Tensor,
    next_value: torch.Tensor,
    gamma: float | torch.Tensor,
    alpha: float,
    tail: Tail = "lower",
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    r"""One-step nested-CVaR target, Rockafellar-Uryasev target and advantage.

    .. math::

        y_t = r_t + \gamma (1 - \mathrm{terminated}_t) V_\alpha(x_{t+1}), \qquad
        g_t = q_\alpha(x_t) + \tfrac{1}{\alpha} \min\big(y_t - q_\alpha(x_t), 0\big), \qquad
        A_t = g_t - V_\alpha(x_t)

    (``max`` instead of ``min`` for ``tail="upper"``, a critic of costs; ``alpha = 1``:
    ``g = y``, the TD(0) target and TD error). Pure function, all shapes ``[..., 1]``
    (broadcastable); ``terminated`` boolean. The outputs are detached from nothing: pass
    detached values for targets.

    Returns:
        ``(y, g, A)``.

    Examples:
        >>> import torch
        >>> from firl_torchrl.objectives.nested import nested_cvar_advantage
        >>> r = torch.tensor([[0.0], [0.0]])  # a fall (terminal, 0) and a success (+10)
        >>> term = torch.tensor([[True], [False]])
        >>> y, g, a = nested_cvar_advantage(
        ...     r, term, value=torch.full((2, 1), 9.0), var=torch.full((2, 1), 10.0),
        ...     next_value=torch.tensor([[0.0], [10.0]]), gamma=1.0, alpha=0.1)
        >>> y.squeeze(-1), g.squeeze(-1), a.squeeze(-1)
        (tensor([ 0., 10.]), tensor([-90.,  10.]), tensor([-99.,   1.]))
    """
    not_term = (~terminated.bool()).to(next_value.dtype)
    y = reward + gamma * not_term * next_value
    if alpha == 1.0:
        g = y
    elif tail == "lower":
        g = var + (y - var).clamp_max(0.0) / alpha
    else:
        g = var + (y - var).clamp_min(0.0) / alpha
    return y, g, g - value
