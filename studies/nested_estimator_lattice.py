"""T3 of issue 9: FiRL's nested-CVaR learner on the lattice model of DirectionalTerrain-contour.

Trains a categorical actor (8 moves) and the nested-CVaR critic with ``FiRLNestedLoss`` +
``NestedCVaR`` (:func:`firl_torchrl.recipes.tabular.train_tabular`) on
:func:`firl_torchrl.exact.directional_lattice.directional_lattice` (shaped reward), at
``alpha = 0.1`` and ``alpha = 1``, and judges the result against the exact solver
(``TabularMDP.solve``): ``V_alpha(start)`` against the exact optimum, the greedy policy's
most likely path against the exact one, and the greedy policy's exact fall probability,
success and nested value (``TabularMDP.evaluate``).

``python studies/nested_estimator_lattice.py [--cell 0.5] [--iterations 60] [--seeds 1]
[--explore 0.0] [--onehot] [--action-conditioned]`` (``--explore w``: start a fraction ``w`` of the episodes in a
uniformly drawn cell, so that the critic sees the cells off the current path;
``--action-conditioned``: the critic's VaR atom is that of ``y | x, a``, ``NestedCVaRQCritic``).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import torch

from firl_torchrl.exact.directional_lattice import directional_lattice
from firl_torchrl.recipes.tabular import greedy_report, train_tabular


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cell", type=float, default=0.5)
    parser.add_argument("--iterations", type=int, default=60)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--explore", type=float, default=0.0)
    parser.add_argument("--onehot", action="store_true")
    parser.add_argument("--action-conditioned", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    mdp = directional_lattice(cell=args.cell, reward="shaped")
    if args.onehot:
        mdp = dataclasses.replace(mdp, features=None)
    gamma = mdp.info["gamma"]
    start = int(torch.argmax(mdp.start))
    uniform = (~mdp.terminal).to(mdp.start.dtype)
    train_mdp = dataclasses.replace(
        mdp, start=(1 - args.explore) * mdp.start + args.explore * uniform / uniform.sum()
    )
    print(f"lattice cell {args.cell} m: {mdp.num_states} states, gamma per move {gamma:.4f}")
    print(
        "| alpha | seed | V_alpha(start) learned | exact | greedy path = exact | greedy P(fall) "
        "| success | greedy nested value | s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for alpha in (0.1, 1.0):
        exact = mdp.solve(gamma, alpha, tol=1e-10)
        for seed in range(args.seeds):
            t = time.perf_counter()
            run = train_tabular(
                train_mdp,
                alpha=alpha,
                gamma=gamma,
                seed=seed,
                iterations=args.iterations,
                num_envs=256,
                steps=32,
                lr=3e-3,
                kappa=0.0,
                action_conditioned=args.action_conditioned,
            )
            rep = greedy_report(run, mdp)
            ev = mdp.evaluate(rep["greedy"], gamma, episodes=2000, alpha=0.1)
            same = mdp.most_likely_path(rep["greedy"]) == mdp.most_likely_path(exact.policy)
            print(
                f"| {alpha} | {seed} | {rep['value'][start].item():.3f} | "
                f"{-exact.value[start].item():.3f} | {same} | {ev['fall']:.3f} | "
                f"{ev['success']:.3f} | {ev['nested_value']:.3f} | "
                f"{time.perf_counter() - t:.0f} |"
            )


if __name__ == "__main__":
    main()
