"""The risk-premium learner against the exact solver: corridors, the contour lattice, the
improvement step (docs/risk_measurements.md quotes its output).

    python studies/risk_premium_lattice.py corridor --length 20 --hazard 0.002 --seeds 0,1,2
    python studies/risk_premium_lattice.py scratch --seeds 0,1,2 --alpha 0.1
    python studies/risk_premium_lattice.py improve --seeds 0,1,2 --alpha 0.1

Each run prints one JSON line per seed (``RESULT {...}``).

* ``corridor``: T2's corridor of ``--length`` cells at ``--hazard`` per step; half the episodes
  start at the entry. Reports P(side) at the fork, the learned V(entry) and the exact nested
  V(entry).
* ``scratch``: the DirectionalTerrain-contour lattice (cell 0.5, shaped reward) from scratch
  (actor on). Reports the learned V(start), the exact nested value of the final stochastic
  policy and of its greedy policy (``TabularMDP.evaluate``), whether the greedy path is the
  exact nested optimum's, its P(fall), and the visit-weighted mean learned kappa on the
  deterministic pairs and on the slip pairs (with the exact kappa of the learned V there).
* ``improve``: fixed behaviour policy = exact mean optimum mixed with ``--mix`` uniform moves;
  only the critic and the head learn. The learned greedy action ``argmax_u E_model[r + gamma
  V(x')] + kappa(x, u)`` (what GAE's samples average to) against the exact nested
  improvement ``argmax_u CVaR_alpha[y | x, u]`` under the policy's exact nested value, on the
  visited *decisive* states (where that improvement excludes the mean-optimal action), with
  the learned kappa and the exact V beside it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import torch

from firl_torchrl.exact import corridor
from firl_torchrl.exact.directional_lattice import directional_lattice
from firl_torchrl.exact.premium import premium_policy_evaluation, tabular_kappa, tabular_one_step
from firl_torchrl.recipes.tabular import premium_report, train_tabular_premium


def _lattice(onehot: bool = False):
    mdp = directional_lattice(cell=0.5, reward="shaped")
    gamma = mdp.info["gamma"]
    return (dataclasses.replace(mdp, features=None) if onehot else mdp), gamma


def _pair_stats(mdp, gamma, alpha, counts, kappa, value):
    live = ~mdp.terminal
    det = (mdp.probs.max(-1).values > 1 - 1e-12) & live[:, None]
    slip = ~det & live[:, None]
    w = counts.double()
    kx = tabular_kappa(mdp, value.double(), gamma, alpha)

    def wm(x, m):
        return float((w * m * x).sum() / (w * m).sum().clamp_min(1e-12))

    return {
        "kappa_det": wm(kappa, det),
        "kappa_slip": wm(kappa, slip),
        "kappa_slip_exact_of_learned_V": wm(kx, slip),
        "reward_scale": float(mdp.reward[live].abs().mean()),
    }


def corridor_run(args):
    mdp = corridor(length=args.length, hazard=args.hazard)
    ex = mdp.solve(0.99, args.alpha, tol=1e-10)
    start = torch.zeros_like(mdp.start)
    start[0] = start[1] = 0.5
    explore = dataclasses.replace(mdp, start=start)
    for seed in args.seeds:
        t = time.perf_counter()
        run = train_tabular_premium(explore, alpha=args.alpha, seed=seed, **_budget(args))
        rep = premium_report(run, mdp)
        out = {
            "length": args.length,
            "hazard": args.hazard,
            "seed": seed,
            "p_side": float(rep["probs"][0, 1]),
            "V_entry": float(rep["value"][1]),
            "V_entry_exact": float(-ex.value[1]),
            "s": round(time.perf_counter() - t, 1),
        }
        print("RESULT " + json.dumps(out), flush=True)


def scratch_run(args):
    mdp, g = _lattice(args.onehot)
    s0 = int(mdp.start.argmax())
    ex = mdp.solve(g, args.alpha, tol=1e-10)
    for seed in args.seeds:
        t = time.perf_counter()
        run = train_tabular_premium(mdp, alpha=args.alpha, gamma=g, seed=seed, **_budget(args))
        rep = premium_report(run, mdp)
        pi = rep["probs"].double()
        v_pi = premium_policy_evaluation(mdp, pi, g, args.alpha, tol=1e-9)
        greedy = rep["greedy"]
        ev = mdp.evaluate(greedy, g, episodes=64, alpha=args.alpha)
        out = {
            "alpha": args.alpha,
            "seed": seed,
            "V_start": float(rep["value"][s0]),
            "V_exact_own_policy": float(v_pi[s0]),
            "V_exact_own_greedy": ev["nested_value"],
            "V_exact_optimum": float(-ex.value[s0]),
            "greedy_is_exact_path": mdp.most_likely_path(greedy) == mdp.most_likely_path(ex.policy),
            "greedy_fall": ev["fall"],
            **_pair_stats(mdp, g, args.alpha, run.counts, rep["kappa"].double(), rep["value"]),
            "s": round(time.perf_counter() - t, 1),
        }
        print("RESULT " + json.dumps(out), flush=True)


def improve_run(args):
    mdp, g = _lattice(args.onehot)
    A = mdp.num_actions
    mean_opt = mdp.solve(g, 1.0, tol=1e-10).policy
    pi_b = (1 - args.mix) * torch.nn.functional.one_hot(mean_opt, A).double() + args.mix / A
    v_b = premium_policy_evaluation(mdp, pi_b, g, args.alpha, tol=1e-10)

    def q(value, kappa):
        return (mdp.probs * tabular_one_step(mdp, value, g)).sum(-1) + kappa

    qx = q(v_b, tabular_kappa(mdp, v_b, g, args.alpha))
    ok = qx >= qx.max(-1, keepdim=True).values - 1e-9  # the exact improvement (tie set)
    keeps_mean = ok.gather(1, mean_opt[:, None])[:, 0]
    live = ~mdp.terminal
    for seed in args.seeds:
        t = time.perf_counter()
        run = train_tabular_premium(
            mdp, alpha=args.alpha, gamma=g, seed=seed, fixed_policy=pi_b, **_budget(args)
        )
        rep = premium_report(run, mdp)
        v_l, k_l = rep["value"].double(), rep["kappa"].double()
        hit = ok.gather(1, q(v_l, k_l).argmax(-1)[:, None])[:, 0]
        hit_exact_v = ok.gather(1, q(v_b, k_l).argmax(-1)[:, None])[:, 0]
        visited = (run.counts.sum(-1) > 0) & live
        decisive = visited & ~keeps_mean
        s0 = int(mdp.start.argmax())
        out = {
            "alpha": args.alpha,
            "seed": seed,
            "n_decisive": int(decisive.sum()),
            "match_decisive": float(hit[decisive].double().mean()),
            "match_decisive_exact_V": float(hit_exact_v[decisive].double().mean()),
            "match_visited": float(hit[visited].double().mean()),
            "mean_optimal_matches_visited": float(keeps_mean[visited].double().mean()),
            "V_start": float(v_l[s0]),
            "V_start_exact": float(v_b[s0]),
            "V_abs_err_visited": float((v_l - v_b)[visited].abs().mean()),
            **_pair_stats(mdp, g, args.alpha, run.counts, k_l, rep["value"]),
            "s": round(time.perf_counter() - t, 1),
        }
        print("RESULT " + json.dumps(out), flush=True)


def _budget(args) -> dict:
    return {
        "iterations": args.iterations,
        "num_envs": args.num_envs,
        "steps": args.steps,
        "epochs": args.epochs,
        "minibatches": args.minibatches,
        "lr": args.lr,
        "anneal_lr": args.anneal_lr,
        "lmbda": args.lmbda,
        "hidden": tuple(args.hidden),
        "polyak": None if args.polyak <= 0 else args.polyak,
        "event_logit_init": args.event_logit_init,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("what", choices=("corridor", "scratch", "improve"))
    p.add_argument("--seeds", type=lambda s: [int(x) for x in s.split(",")], default=[0, 1, 2])
    p.add_argument("--alpha", type=float, default=0.1)
    p.add_argument("--length", type=int, default=10)
    p.add_argument("--hazard", type=float, default=0.01)
    p.add_argument("--mix", type=float, default=0.3)
    p.add_argument("--iterations", type=int, default=30)
    p.add_argument("--num-envs", type=int, default=256)
    p.add_argument("--steps", type=int, default=32)
    p.add_argument("--epochs", type=int, default=8)
    p.add_argument("--minibatches", type=int, default=8)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--anneal-lr", action="store_true")
    p.add_argument("--lmbda", type=float, default=0.95)
    p.add_argument("--hidden", type=int, nargs="+", default=[64])
    p.add_argument("--polyak", type=float, default=0.95, help="<= 0: no target critic")
    p.add_argument("--event-logit-init", type=float, default=-5.0)
    p.add_argument("--onehot", action="store_true", help="lattice: one-hot state features")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    {"corridor": corridor_run, "scratch": scratch_run, "improve": improve_run}[args.what](args)


if __name__ == "__main__":
    main()
