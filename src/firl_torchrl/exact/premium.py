r"""The exact risk premium of a tabular model, and policy iteration on ``r + kappa``.

For a policy ``pi`` the nested value (mean over the policy's own action, lower-tail CVaR over
the transition) satisfies

.. math::

    V(x) = \mathbb E_{a \sim \pi}\, \mathrm{CVaR}_\alpha[\, y \mid x, a \,]
         = \mathbb E_{a \sim \pi}\big[\, \mathbb E[y \mid x, a] + \kappa(x, a) \,\big],
    \qquad y = r + \gamma (1 - \mathrm{terminated}) V(x'),

so ``V`` is the ordinary (risk-neutral) value of the same MDP with the reward
``r~ = r + kappa(x, a)`` (:mod:`firl_torchrl.risk.premium`: the premium ``kappa`` and its
two-point closed form). This module holds the exact tabular side: the premium of a tabular
model given ``V`` (:func:`tabular_kappa`) and policy iteration on ``r + kappa``
(:func:`premium_policy_iteration`), which reaches the nested optimum of
:func:`~firl_torchrl.exact.value_iteration`.

The functions take any object with the attributes of :class:`~firl_torchrl.exact.TabularMDP`
(``next_states [S, A, B]``, ``probs``, ``reward [S, A]``, ``terminal [S]``,
``terminal_reward [S]``).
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
]


def _tables(mdp: Any) -> tuple[torch.Tensor, ...]:
    """``(next_states, probs, reward, terminal, terminal_reward)`` in float64."""
    try:
        ns, pr, rw = mdp.next_states, mdp.probs, mdp.reward
        term, entry = mdp.terminal, mdp.terminal_reward
    except AttributeError as err:
        raise TypeError(
            "mdp must carry next_states [S, A, B], probs, reward [S, A], terminal [S] and "
            f"terminal_reward [S] (a firl_torchrl.exact.TabularMDP); {err}."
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
        >>> from firl_torchrl.exact import tabular_kappa, three_state_example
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
