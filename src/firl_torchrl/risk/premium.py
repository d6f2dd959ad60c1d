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
termination-event head estimates), the exact premium of a tabular model given ``V``
(:func:`tabular_kappa`) and policy iteration on ``r + kappa`` (:func:`premium_policy_iteration`).

Tabular functions take any object with the attributes of
:class:`~firl_torchrl.envs.tabular.TabularMDP` (``next_states [S, A, B]``, ``probs``,
``reward [S, A]``, ``terminal [S]``, ``terminal_reward [S]``): the pure mathematics imports
no env code.
"""

from __future__ import annotations

from typing import Any

import torch

from firl_torchrl.risk.cvar import check_alpha, cvar

__all__ = [
    "premium_policy_evaluation",
    "premium_policy_iteration",
    "tabular_kappa",
    "tabular_one_step",
    "two_point_cvar",
    "two_point_kappa",
]


def _check_prob(p: torch.Tensor, name: str = "p") -> None:
    if not torch.is_tensor(p) or not p.is_floating_point():
        raise ValueError(f"{name} must be a floating-point tensor of probabilities, got {p!r}.")
    if not bool(((p >= 0) & (p <= 1)).all()):
        raise ValueError(
            f"{name} must lie in [0, 1] (a probability), got values in "
            f"[{float(p.min()):.6g}, {float(p.max()):.6g}]; pass sigmoid(logit)."
        )


def two_point_kappa(
    p: torch.Tensor, y_event: torch.Tensor, y_other: torch.Tensor, alpha: float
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
    _check_prob(p)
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


# ---------------------------------------------------------------------------- tabular
def _tables(mdp: Any) -> tuple[torch.Tensor, ...]:
    """``(next_states, probs, reward, terminal, terminal_reward)`` in float64."""
    try:
        ns, pr, rw = mdp.next_states, mdp.probs, mdp.reward
        term, entry = mdp.terminal, mdp.terminal_reward
    except AttributeError as err:
        raise TypeError(
            "mdp must carry next_states [S, A, B], probs, reward [S, A], terminal [S] and "
            f"terminal_reward [S] (a firl_torchrl.envs.tabular.TabularMDP); {err}."
        ) from None
    f64 = torch.float64
    return ns, pr.to(f64), rw.to(f64), term, entry.to(f64)


def tabular_one_step(mdp: Any, value: torch.Tensor, gamma: float) -> torch.Tensor:
    r"""``[S, A, B]`` one-step targets ``y = r(s, a) + entry(s') + gamma V(s')`` of a tabular
    model (``V = 0`` at terminal states; ``entry``: the reward of entering a terminal state).
    ``value``: ``[S]``. Rows of terminal states are meaningless (their premium is 0)."""
    ns, _, rw, term, entry = _tables(mdp)
    v = torch.where(term, 0.0, value.to(torch.float64))
    return rw[..., None] + entry[ns] + gamma * v[ns]


def tabular_kappa(mdp: Any, value: torch.Tensor, gamma: float, alpha: float) -> torch.Tensor:
    r"""Exact premium ``kappa[s, a] = CVaR_alpha[y | s, a] - E[y | s, a]`` of a tabular model.

    ``y`` as in :func:`tabular_one_step` with the given ``value`` ``[S]`` (reward form); the
    CVaR is the lower tail of the successor distribution ``probs[s, a]``
    (:func:`~firl_torchrl.risk.cvar` with weights). Returns ``[S, A]`` float64, ``<= 0``, and
    ``0`` on terminal states and on deterministic pairs.

    Examples:
        >>> import torch
        >>> from firl_torchrl.envs.tabular import three_state_example
        >>> from firl_torchrl.risk.premium import tabular_kappa
        >>> mdp = three_state_example()  # risky: 5% slip to 0, else +10; safe: +8
        >>> tabular_kappa(mdp, torch.zeros(4), 0.99, 0.1)[0]
        tensor([-4.5000,  0.0000], dtype=torch.float64)
    """
    a = check_alpha(alpha)
    _, pr, _, term, _ = _tables(mdp)
    y = tabular_one_step(mdp, value, gamma)
    mean = (pr * y).sum(-1)
    k = cvar(y, a, tail="lower", dim=-1, weights=pr) - mean
    # CVaR <= mean holds exactly; the clamp removes float rounding of a point mass only
    k = torch.where(k > 0, torch.zeros_like(k), k)
    return torch.where(term[:, None], 0.0, k)


def premium_policy_evaluation(
    mdp: Any,
    policy: torch.Tensor,
    gamma: float,
    alpha: float,
    *,
    tol: float = 1e-12,
    max_outer: int = 500,
) -> torch.Tensor:
    r"""The nested value of ``policy`` as the risk-neutral value of ``r + kappa``.

    Repeat: freeze ``kappa = tabular_kappa(V)``, solve the risk-neutral linear system
    ``V = r_pi + kappa_pi + gamma P_pi V`` (entry rewards included, ``V = 0`` at terminal
    states), until ``V`` stops moving (``tol``, sup norm). Frozen-kappa evaluation is not a
    contraction in general: ``kappa`` must be recomputed with ``V`` (this loop does).

    Args:
        policy: ``[S, A]`` action probabilities (float) or ``[S]`` actions (long).

    Raises:
        RuntimeError: no fixed point within ``max_outer`` outer iterations.
    """
    ns, pr, rw, term, entry = _tables(mdp)
    S, A, _ = ns.shape
    pi = policy
    if not pi.is_floating_point():
        pi = torch.nn.functional.one_hot(pi.long(), A)
    pi = pi.to(torch.float64)
    w = pi[..., None] * pr  # [S, A, B]
    P = torch.zeros(S, S, dtype=torch.float64)
    P.index_put_((torch.arange(S)[:, None, None].expand_as(ns), ns), w, accumulate=True)
    P[:, term] = 0.0
    P[term] = 0.0
    r_entry = (pr * entry[ns]).sum(-1)  # [S, A]
    M = torch.eye(S, dtype=torch.float64) - gamma * P
    V = torch.zeros(S, dtype=torch.float64)
    for _ in range(max_outer):
        kap = tabular_kappa(mdp, V, gamma, alpha)
        rbar = (pi * (rw + r_entry + kap)).sum(-1)
        rbar[term] = 0.0
        Vn = torch.linalg.solve(M, rbar)
        if (Vn - V).abs().max() < tol:
            return Vn
        V = Vn
    raise RuntimeError(
        f"premium_policy_evaluation: no fixed point within max_outer={max_outer} iterations "
        f"(last change {(Vn - V).abs().max().item():.3g}); raise max_outer or tol."
    )


def premium_policy_iteration(
    mdp: Any, gamma: float, alpha: float, *, max_iters: int = 200, tol: float = 1e-12
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Policy iteration on ``r~ = r + kappa``: evaluate (:func:`premium_policy_evaluation`),
    improve greedily on ``r~(s, a) + gamma E[V(s')] = CVaR_alpha[y | s, a]`` (keeping the
    current action on ties within ``1e-12``), until the policy is stable.

    Returns:
        ``(policy [S] long, value [S] float64)``: the reward-form nested optimum, to be
        compared with ``-mdp.solve(gamma, alpha).value``.
    """
    ns, pr, _, term, _ = _tables(mdp)
    pi = torch.zeros(ns.shape[0], dtype=torch.long)
    for _ in range(max_iters):
        V = premium_policy_evaluation(mdp, pi, gamma, alpha, tol=tol)
        y = tabular_one_step(mdp, V, gamma)
        Q = (pr * y).sum(-1) + tabular_kappa(mdp, V, gamma, alpha)
        keep = Q.gather(1, pi[:, None])[:, 0] >= Q.max(-1).values - 1e-12
        new = torch.where(keep | term, pi, Q.argmax(-1))
        if torch.equal(new, pi):
            return pi, V
        pi = new
    raise RuntimeError(f"premium_policy_iteration did not converge in {max_iters} iterations.")
