"""The exact nested-CVaR optimum of a small MDP, the ground truth learners are judged against.

``firl.exact.value_iteration`` solves ``V(x) = min_u { c(x, u) + gamma * CVaR_alpha[V(X')] }``
(costs, the upper tail) on a tabular model ``(P [S, A, S'], c [S, A], gamma, alpha)``. On this
three-step chain a mean-optimal agent takes the risky branch (a 10% catastrophe, a better
mean) and the CVaR_0.1 agent takes the safe one: the two objectives disagree, which is what a
risk-sensitive method must reproduce (and the value FiRL's critic is checked against).

Run: ``python examples/exact_nested_cvar.py`` (pure torch, under a second after the import).
"""

from __future__ import annotations

import torch

import firl_torchrl as firl

P_CAT, COST_CAT, COST_SAFE = 0.1, 8.0, 1.0  # the catastrophe's probability and costs
GAMMA = 0.99


def chain() -> tuple[torch.Tensor, torch.Tensor]:
    """States 0 = start, 1 = safe, 2 = risky, 3 = catastrophe, 4 = end (absorbing, free);
    at the start action 0 goes to safe, action 1 to risky."""
    P = torch.zeros(5, 2, 5)
    P[0, 0, 1] = P[0, 1, 2] = 1.0
    P[1, :, 4] = 1.0
    P[2, :, 4], P[2, :, 3] = 1.0 - P_CAT, P_CAT
    P[3, :, 4] = P[4, :, 4] = 1.0
    c = torch.zeros(5, 2)
    c[1] = COST_SAFE
    c[3] = COST_CAT / GAMMA  # discounted back to the risky state: COST_CAT
    return P, c


def main() -> dict[float, int]:
    P, c = chain()
    choice = {}
    for alpha in (1.0, 0.1):  # alpha = 1: the mean (risk neutral); 0.1: the worst 10%
        res = firl.exact.value_iteration((P, c, GAMMA, alpha), tol=1e-10)
        q = res.q_values[0]  # the start's action costs: [safe, risky]
        choice[alpha] = int(res.policy[0])
        print(
            f"alpha={alpha:<4} Q(start, safe) = {q[0]:.3f}  Q(start, risky) = {q[1]:.3f}  "
            f"-> {'risky' if choice[alpha] else 'safe'} ({int(res.iterations)} backups)"
        )
    return choice


if __name__ == "__main__":
    main()
