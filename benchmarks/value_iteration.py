"""Benchmark: nested-CVaR value iteration on a large random sparse MDP.

The issue's bar: a 10,000-state, 8-action MDP with 8 successors per pair (sparse form,
gamma=0.95, alpha=0.1) converges to a Bellman residual of 1e-6 in under 2 s on the project
machine. This script builds that MDP (successors uniform over the states, probabilities
``U(0, 1)`` normalised per pair, costs ``U(0, 1)``, seed 0), times
:func:`firl_torchrl.exact.value_iteration` (best of ``--repeats`` runs after a warm-up), and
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

from firl_torchrl.exact import CVaRBellmanOperator, value_iteration
from firl_torchrl.risk import cvar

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


def run_suite(ns, pr, c, args):
    """Every timed run at the current torch thread count; returns (rows, parts, gap)."""
    S, A, B = c.shape[0], c.shape[1], ns.shape[-1]
    op = CVaRBellmanOperator((ns, pr), c, args.gamma, args.alpha)
    op_mean = CVaRBellmanOperator((ns, pr), c, args.gamma, 1.0)
    rows = []  # (label, best s, median s, backups, sweeps, residual)

    def vi_row(label, operator, repeats, **kw):
        best, med, res = best_of(lambda: value_iteration(operator, tol=args.tol, **kw), repeats)
        rows.append((label, best, med, res.iterations, res.sweeps, res.residuals[-1].item()))
        print(
            f"  {label:58s} best {best:7.3f} s  median {med:7.3f} s  backups "
            f"{res.iterations:4d}  sweeps {res.sweeps:4d}  residual {res.residuals[-1].item():.2e}",
            flush=True,
        )
        return res

    a = args.alpha
    default = vi_row(
        f"value_iteration alpha={a} (default: eval_steps=8, extrapolate)", op, args.repeats
    )
    vi_row(f"value_iteration alpha={a} eval_steps=16, extrapolate", op, args.repeats, eval_steps=16)
    vi_row(f"value_iteration alpha={a} eval_steps=0, extrapolate", op, args.repeats, eval_steps=0)
    vi_row(
        f"value_iteration alpha={a} eval_steps=8, no extrapolation",
        op,
        args.repeats,
        extrapolate=False,
    )
    plain = vi_row(
        f"value_iteration alpha={a} plain VI (eval_steps=0, no extrapolation)",
        op,
        1,
        eval_steps=0,
        extrapolate=False,
    )
    vi_row("value_iteration alpha=1 (default)", op_mean, args.repeats)
    best, med, (_, it_ev, res_ev) = best_of(
        lambda: expected_value_iteration(ns, pr, c, args.gamma, args.tol), args.repeats
    )
    rows.append(
        (
            "BASELINE expected-value VI, hand loop (plain VI, no sort)",
            best,
            med,
            it_ev,
            it_ev,
            res_ev,
        )
    )
    print(
        f"  {rows[-1][0]:58s} best {best:7.3f} s  median {med:7.3f} s  backups {it_ev:4d}"
        f"  sweeps {it_ev:4d}  residual {res_ev:.2e}"
    )
    gap = (default.value - plain.value).abs().max().item()
    print(f"  max |V(default) - V(plain VI)| = {gap:.2e}")

    V = default.value
    nxt = V.index_select(0, ns.view(-1)).view(S, A, B)
    rows_idx = torch.arange(S)
    prp = pr[rows_idx, default.policy]
    nxp = nxt[rows_idx, default.policy]
    parts = {
        "full backup T (S*A*B atoms)": per_call_ms(lambda: op.backup(V)),
        "  gather V(s')": per_call_ms(lambda: op.next_values(V)),
        "  cvar(...) on [S, A, B]": per_call_ms(lambda: cvar(nxt, a, "upper", weights=pr)),
        "    torch.sort along B": per_call_ms(lambda: torch.sort(nxt, dim=-1, descending=True)),
        "    torch.cumsum along B": per_call_ms(lambda: torch.cumsum(pr, dim=-1)),
        "fixed-policy sweep T_pi (S*B atoms)": per_call_ms(
            lambda: op.policy_backup(V, default.policy)
        ),
        "  cvar(...) on [S, B]": per_call_ms(lambda: cvar(nxp, a, "upper", weights=prp)),
        "expected-value backup (no sort)": per_call_ms(
            lambda: (c + args.gamma * (nxt * pr).sum(-1)).min(-1)
        ),
    }
    for k, v in parts.items():
        print(f"  {k:40s} {v:8.2f} ms (median of 20)")
    return rows, parts, gap


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=10_000)
    parser.add_argument("--actions", type=int, default=8)
    parser.add_argument("--successors", type=int, default=8)
    parser.add_argument("--gamma", type=float, default=0.95)
    parser.add_argument("--alpha", type=float, default=0.1)
    parser.add_argument("--tol", type=float, default=1e-6)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--threads", type=int, nargs="+", default=[1, 2], help="torch.set_num_threads values"
    )
    parser.add_argument("--no-write", action="store_true", help="do not write docs/")
    args = parser.parse_args()
    S, A, B = args.states, args.actions, args.successors
    ns, pr, c = random_sparse_mdp(S, A, B)
    sections = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        load0 = os.getloadavg()
        print(f"torch threads = {threads}, load average {load0[0]:.2f}", flush=True)
        rows, parts, gap = run_suite(ns, pr, c, args)
        sections.append((threads, load0, os.getloadavg(), rows, parts, gap))
    if args.no_write:
        return
    lines = [
        "# Benchmark: nested-CVaR value iteration",
        "",
        "Written by `benchmarks/value_iteration.py`; rerun it to refresh. The issue's bar: "
        f"S={S}, A={A}, B={B} successors per pair (sparse), gamma={args.gamma}, "
        f"alpha={args.alpha}, Bellman residual <= {args.tol:g} in under 2 s.",
        "",
        f"MDP: successors uniform over the states, probabilities U(0,1) normalised per pair, "
        f"costs U(0,1), seed 0; float64. Machine: {platform.machine()}, {os.cpu_count()} cores "
        f"shared with other jobs, torch {torch.__version__}. Times are wall-clock seconds, best "
        f"and median of {args.repeats} runs after a warm-up (plain VI: one run). A *backup* is "
        "one full Bellman backup `T` (all actions); a *sweep* is any operator application "
        "(backups plus fixed-policy sweeps `T_pi`). The ratio is best time over the best time "
        "of the baseline (a hand-written plain expected-value VI: gather, weighted sum, min).",
        "",
    ]
    for threads, load0, load1, rows, parts, gap in sections:
        baseline = rows[-1][1]
        lines += [
            f"## torch.set_num_threads({threads})",
            "",
            f"Load average (1/5/15 min) at start {load0[0]:.2f}/{load0[1]:.2f}/{load0[2]:.2f}, "
            f"at end {load1[0]:.2f}/{load1[1]:.2f}/{load1[2]:.2f} on {os.cpu_count()} cores.",
            "",
            "| run | best (s) | median (s) | backups | sweeps | final residual | vs baseline |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for label, b, m, it, sw, r in rows:
            lines.append(
                f"| {label} | {b:.3f} | {m:.3f} | {it} | {sw} | {r:.2e} | {b / baseline:.2f}x |"
            )
        lines += [
            "",
            f"Largest gap between the default and the plain-VI values: {gap:.2e} (each lies "
            f"within gamma*tol/(1-gamma) = {args.gamma * args.tol / (1 - args.gamma):.1e} of V*).",
            "",
            "| where one sweep's time goes (median of 20 calls) | ms |",
            "|---|---:|",
        ]
        lines += [f"| {k.strip()} | {v:.2f} |" for k, v in parts.items()]
        lines.append("")
    lines += [
        "Reading: with gamma=0.95, plain VI needs about 240 backups to reach 1e-6 (the error's "
        "constant mode decays like gamma^k), each a full `[S, A, B]` CVaR (sort + cumsum). The "
        "MacQueen-Porteus shift removes that constant mode (CVaR is translation equivariant, so "
        "the bounds hold) and modified policy iteration replaces most full backups by "
        "fixed-policy sweeps that read only the chosen action's `[S, B]` successors.",
        "",
    ]
    DOC.parent.mkdir(parents=True, exist_ok=True)
    DOC.write_text("\n".join(lines))
    print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
