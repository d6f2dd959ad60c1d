"""Exact: how much the nested CVaR_alpha optimum of DirectionalTerrain-contour loses when it must
pass the slip disc's centre line at a given lateral offset (a "gate").

The crossing policies FiRL learns cut the disc's edge at 0.4-0.7 m from its centre line, on the
side where the detours pass at 1.1 m (docs/risk_measurements.md, "Levers on the path"). This script asks the
exact lattice model (``firl_torchrl.exact.directional_lattice``: cell 0.25 m, speed 2 m/s, king
moves, the shaped reward) what such a path is worth: for each gate offset ``y0`` every move into
a cell of the column ``x = slip_center_x`` other than ``(x, y0)`` is given a reward of -1e3
(a wall), the constrained nested optimum is solved (``TabularMDP.solve``) and its policy is
scored on the unconstrained MDP (``evaluate``: nested value, P(fall), success). The margin of a
gate is the unconstrained optimum's nested value minus the gate's.

    python studies/path_levers_gates.py [--alpha 0.1] [--gates -1.5,-1.25,...]
"""

from __future__ import annotations

import argparse
import copy

import torch

from firl_torchrl.exact.directional_lattice import directional_lattice

WALL = -1e3


def gated(mdp, y0: float):
    """A copy of ``mdp`` whose column ``x = slip_center_x`` is a wall except at ``(x, y0)``."""
    xy = mdp.info["xy"]
    cx, _ = mdp.info["slip_center"]
    n = xy.shape[0]
    column = (xy[:, 0] - cx).abs() < 1e-9
    blocked = column & ((xy[:, 1] - y0).abs() > 1e-9)
    blocked_idx = torch.zeros(mdp.num_states, dtype=torch.bool)
    blocked_idx[:n] = blocked
    enters = blocked_idx[mdp.next_states] & (mdp.probs > 0)  # [S, A, B]
    g = copy.copy(mdp)
    g.reward = torch.where(enters.any(-1), torch.full_like(mdp.reward, WALL), mdp.reward)
    return g


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--alpha", type=float, default=0.1)
    ap.add_argument("--gates", default="-1.5,-1.25,-1.0,-0.75,-0.5,-0.25,0.0,0.5,1.0,1.25")
    a = ap.parse_args()
    torch.set_num_threads(1)
    mdp = directional_lattice(cell=0.25, speed=2.0, connectivity=8, reward="shaped")
    gam = mdp.info["gamma"]
    best = mdp.solve(gam, a.alpha, tol=1e-9)
    v_best = mdp.evaluate(best, gam, episodes=1, alpha=a.alpha)
    print(
        f"alpha {a.alpha:g}: the optimum's nested value {v_best['nested_value']:.3f}, "
        f"P(fall) {v_best['fall']:.3f}"
    )
    print("| gate y0 (m) | nested value | margin of the optimum | P(fall) | success |")
    print("|---|---|---|---|---|")
    for y0 in (float(v) for v in a.gates.split(",")):
        res = gated(mdp, y0).solve(gam, a.alpha, tol=1e-9)
        ev = mdp.evaluate(res, gam, episodes=1, alpha=a.alpha)
        print(
            f"| {y0:+.2f} | {ev['nested_value']:.3f} | {v_best['nested_value'] - ev['nested_value']:.3f} "
            f"| {ev['fall']:.3f} | {ev['success']:.3f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
