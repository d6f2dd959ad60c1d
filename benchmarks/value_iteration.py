"""Benchmark: nested-CVaR value iteration on a large random sparse MDP.

The issue's bar: a 10,000-state, 8-action MDP with 8 successors per pair (sparse form,
gamma=0.95, alpha=0.1) converges to a Bellman residual of 1e-6 in under 2 s on the project
machine. This script builds that MDP (successors uniform over the states, probabilities
``U(0, 1)`` normalised per pair, costs ``U(0, 1)``, seed 0), times
:func:`firl_torchrl.risk.value_iteration` (best of ``--repeats`` runs after a warm-up), and
compares, in the same process, with

* the same code at ``alpha=1`` (CVaR is the mean; it still sorts),
* plain value iteration (``eval_steps=0``) at ``alpha=0.1``,
* a hand-written expected-value value iteration (gather, weighted sum, min; no sort): the
  floor any CVaR backup is measured against.

It prints the figures and writes the table to ``docs/bench_value_iteration.md``.

Run: ``python benchmarks/value_iteration.py [--repeats 3] [--threads N]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import torch

from firl_torchrl.risk import CVaRBellmanOperator, cvar, value_iteration

DOC = Path(__file__).resolve().parents[1] / "docs" / "bench_value_iteration.md"


def random_sparse_mdp(S: int, A: int, B: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    next_states = torch.randint(0, S, (S, A, B), generator=g)
    probs = torch.rand(S, A, B, generator=g, dtype=torch.float64)
    probs = probs / probs.sum(-1, keepdim=True)
    cost = torch.rand(S, A, generator=g, dtype=torch.float64)
    return next_states, probs, cost


def expected_value_iteration(next_states, probs, cost, gamma, tol, max_iters=100_000):
    """Plain risk-neutral VI, ``V <- min_a c + gamma * sum_b p_b V(s'_b)``: the baseline."""
    V = torch.zeros(cost.shape[0], dtype=cost.dtype)
    flat = next_states.view(-1)
    for it in range(1, max_iters + 1):
        TV = (cost + gamma * (V.index_select(0, flat).view(probs.shape) * probs).sum(-1)).min(-1)
        TV = TV.values
        residual = (TV - V).abs().max().item()
        V = TV
        if residual <= tol:
            return V, it, residual
    raise RuntimeError("expected-value VI did not converge")


def best_of(fn, repeats: int):
    fn()  # warm-up
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), sorted(times)[len(times) // 2], out


def per_call_ms(fn, n: int = 20) -> float:
    fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * sorted(times)[n // 2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=10_000)
    parser.add_argument("--actions", type=int, default=8)
    parser.add_argument("--successors", type=int, default=8)
    parser.add_argument("--gamma", type=float, default=0.95)
    parser.add_argument("--alpha", type=float, default=0.1)
    parser.add_argument("--tol", type=float, default=1e-6)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads")
    parser.add_argument("--eval-steps", type=int, nargs="+", default=[8, 16])
    parser.add_argument("--no-write", action="store_true", help="do not write docs/")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    S, A, B = args.states, args.actions, args.successors
    ns, pr, c = random_sparse_mdp(S, A, B)
    op = CVaRBellmanOperator((ns, pr), c, args.gamma, args.alpha)
    op_mean = CVaRBellmanOperator((ns, pr), c, args.gamma, 1.0)
    load0 = os.getloadavg()

    rows = []  # (label, best s, median s, full backups, sweeps, residual)

    def vi_row(label, operator, eval_steps, repeats):
        best, med, res = best_of(
            lambda: value_iteration(operator, tol=args.tol, eval_steps=eval_steps), repeats
        )
        rows.append((label, best, med, res.iterations, res.sweeps, res.residuals[-1].item(), res))
        print(
            f"{label:48s} best {best:7.3f} s  median {med:7.3f} s  backups {res.iterations:4d}"
            f"  sweeps {res.sweeps:4d}  residual {res.residuals[-1].item():.2e}",
            flush=True,
        )
        return res

    results = {}
    for m in args.eval_steps:
        results[m] = vi_row(
            f"value_iteration alpha={args.alpha} eval_steps={m}", op, m, args.repeats
        )
    vi_row(
        f"value_iteration alpha=1 eval_steps={args.eval_steps[0]}",
        op_mean,
        args.eval_steps[0],
        args.repeats,
    )
    plain = vi_row(f"value_iteration alpha={args.alpha} eval_steps=0 (plain VI)", op, 0, 1)

    best, med, (V_ev, it_ev, res_ev) = best_of(
        lambda: expected_value_iteration(ns, pr, c, args.gamma, args.tol), args.repeats
    )
    rows.append(
        ("expected-value VI, hand loop (no sort; baseline)", best, med, it_ev, it_ev, res_ev, None)
    )
    print(
        f"{rows[-1][0]:48s} best {best:7.3f} s  median {med:7.3f} s  backups {it_ev:4d}"
        f"  sweeps {it_ev:4d}  residual {res_ev:.2e}"
    )
    baseline = best
    first = results[args.eval_steps[0]]
    gap = (first.value - plain.value).abs().max().item()
    print(
        f"max |V(eval_steps={args.eval_steps[0]}) - V(plain VI)| = {gap:.2e} "
        f"(bound 2*gamma*tol/(1-gamma) = {2 * args.gamma * args.tol / (1 - args.gamma):.2e})"
    )

    # where the time of one sweep goes
    V = first.value
    rows_idx = torch.arange(S)
    nsp, prp = ns[rows_idx, first.policy], pr[rows_idx, first.policy]
    nxt = V.index_select(0, ns.view(-1)).view(S, A, B)
    parts = {
        "full backup T (S*A*B atoms)": per_call_ms(lambda: op.backup(V)),
        "  gather V(s')": per_call_ms(lambda: op.next_values(V)),
        "  cvar(...) on [S, A, B]": per_call_ms(lambda: cvar(nxt, args.alpha, "upper", weights=pr)),
        "    torch.sort along B": per_call_ms(lambda: torch.sort(nxt, dim=-1, descending=True)),
        "    torch.cumsum along B": per_call_ms(lambda: torch.cumsum(pr, dim=-1)),
        "fixed-policy sweep T_pi (S*B atoms)": per_call_ms(
            lambda: op.policy_backup(V, first.policy)
        ),
        "  cvar(...) on [S, B]": per_call_ms(
            lambda: cvar(nxt[:, 0], args.alpha, "upper", weights=prp)
        ),
        "expected-value backup (no sort)": per_call_ms(
            lambda: (c + args.gamma * (nxt * pr).sum(-1)).min(-1)
        ),
    }
    del nsp
    for k, v in parts.items():
        print(f"{k:40s} {v:8.2f} ms (median of 20)")
    load1 = os.getloadavg()

    if args.no_write:
        return
    lines = [
        "# Benchmark: nested-CVaR value iteration",
        "",
        "Written by `benchmarks/value_iteration.py`; rerun it to refresh. The issue's bar: "
        f"S={S}, A={A}, B={B} successors per pair (sparse), gamma={args.gamma}, "
        f"alpha={args.alpha}, Bellman residual <= {args.tol:g} in under 2 s.",
        "",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"torch {torch.__version__}, {torch.get_num_threads()} torch threads, float64. Load "
        f"average (1/5/15 min) at start {load0[0]:.2f}/{load0[1]:.2f}/{load0[2]:.2f}, at end "
        f"{load1[0]:.2f}/{load1[1]:.2f}/{load1[2]:.2f} (the cores are shared with other jobs; "
        "timings under load are slower and noisier).",
        "",
        f"Times are wall-clock seconds, best and median of {args.repeats} runs after a warm-up "
        "(plain VI: one run). A *backup* is one full Bellman backup `T` (all actions), a "
        "*sweep* any operator application (backups plus fixed-policy sweeps `T_pi`).",
        "",
        "| run | best (s) | median (s) | backups | sweeps | final residual | vs baseline |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for label, b, m, it, sw, r, _ in rows:
        lines.append(
            f"| {label} | {b:.3f} | {m:.3f} | {it} | {sw} | {r:.2e} | {b / baseline:.1f}x |"
        )
    lines += [
        "",
        f"Largest gap between the `eval_steps={args.eval_steps[0]}` and plain-VI values: {gap:.2e} "
        f"(each is within gamma*tol/(1-gamma) = {args.gamma * args.tol / (1 - args.gamma):.1e} "
        "of V*).",
        "",
        "Where one sweep's time goes (median of 20 calls, ms):",
        "",
        "| part | ms |",
        "|---|---:|",
    ]
    lines += [f"| {k.strip()} | {v:.2f} |" for k, v in parts.items()]
    lines += [
        "",
        "Reading: with gamma=0.95 any scheme needs about 240 operator applications to reach "
        "1e-6 (the contraction rate); plain VI pays a full `[S, A, B]` CVaR (sort + cumsum) for "
        "each. Modified policy iteration (the default, `eval_steps=8`) replaces most of them by "
        "fixed-policy sweeps that read only the chosen action's `[S, B]` successors.",
        "",
    ]
    DOC.parent.mkdir(parents=True, exist_ok=True)
    DOC.write_text("\n".join(lines))
    print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
