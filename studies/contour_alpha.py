"""The risk level you set against the risk you get: FiRL on DirectionalTerrain-contour.

For each CVaR level ``alpha`` of ``--alphas``:

* **exact**: the nested CVaR_alpha optimum of the contour lattice (shaped reward, the model of
  ``firl_torchrl.exact.directional_lattice``, solved by ``TabularMDP.solve``): its P(fall), its
  path (crosses the slip disc or detours) and its margin over the other path: its nested value
  minus the nested value (at the same alpha) of the optimum of the other path's objective
  (the mean optimum crosses, the nested CVaR_0.1 optimum detours). A margin is therefore an
  upper bound on the margin over every policy of the other path;
* **learned**: the runs of ``studies/premium_head.py`` (``method=firl`` at that alpha, one
  row per training seed in ``--runs``) and ``ppo_finsler``'s: fall rate and success of 300
  deterministic evaluation episodes per seed, their mean and spread over seeds.

Writes ``docs/contour_alpha.csv`` (every learned run at the recipe's budget),
``docs/img/contour_alpha.png`` and prints the markdown tables for docs/risk_measurements.md: the levels at the
recipe's budget, FiRL at 1, 2 and 4 times that budget where such runs exist, the alpha where
the exact optimum switches paths (bisection to 0.01) and the event head against the truth at
the pairs each trained policy visits, split by the path it takes.

    python studies/contour_alpha.py [--runs results/premium-head/runs.jsonl]

The runs are grouped by method (:data:`RECIPE_VARIANTS`: the premium_head.py variants equal to
``method=firl`` and ``method=ppo_finsler``, and the control ``st15_oracle``: the recipe with the
env's own fall law as its event head, drawn beside; the figure also shades the exact switch
over the lattice models of ``studies/contour_switch_models.py`` when its CSV exists) and by the training start noise each row records:
the task's recipe trains every method on starts spread +-1.5 m since 2026-12-24
(``task.train_env_kwargs.start_noise``); the rows before trained on the env's +-0.25 m and are
drawn beside.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "studies"))
from directional_exact import path_stats  # noqa: E402
from firl_torchrl.exact.directional_lattice import directional_lattice  # noqa: E402

ALPHAS = (1.0, 0.75, 0.5, 0.25, 0.1)


def _lattice(cell: float = 0.25):
    mdp = directional_lattice(cell=cell, speed=2.0, connectivity=8, reward="shaped")
    mdp.info["cell"] = cell
    return mdp


def _crosses(mdp, res) -> bool:
    """Whether the most likely path of the solution ``res`` enters the slip disc."""
    return path_stats(mdp, mdp.most_likely_path(res))[2] < mdp.info["slip_radius"] - 1e-9


def exact_switch(lo: float = 0.5, hi: float = 0.75, tol: float = 0.01, cell: float = 0.25):
    """The alpha where the exact optimum switches paths, by bisection between ``lo`` (detours)
    and ``hi`` (crosses): ``(a, b, margin_a, margin_b)`` with ``b - a <= tol``, the optimum
    detouring at ``a`` and crossing at ``b``, and each one's margin over the other path."""
    mdp = _lattice(cell)
    g = mdp.info["gamma"]
    if _crosses(mdp, mdp.solve(g, lo, tol=1e-9)) or not _crosses(mdp, mdp.solve(g, hi, tol=1e-9)):
        raise ValueError(f"the optimum must detour at lo={lo} and cross at hi={hi}.")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _crosses(mdp, mdp.solve(g, mid, tol=1e-9)) else (mid, hi)
    m = {e["alpha"]: e["margin"] for e in exact((lo, hi), cell)}
    return lo, hi, m[lo], m[hi]


def exact(alphas=ALPHAS, cell: float = 0.25) -> list[dict]:
    """The lattice optimum of each alpha, its path and its margin over the other path."""
    mdp = _lattice(cell)
    g = mdp.info["gamma"]
    sols = {a: mdp.solve(g, a, tol=1e-9) for a in sorted(set(alphas) | {1.0, 0.1})}
    rows = []
    for a in alphas:
        res = sols[a]
        ev = mdp.evaluate(res, g, episodes=1, alpha=a)
        crosses = _crosses(mdp, res)
        other = sols[0.1] if crosses else sols[1.0]
        v_other = mdp.evaluate(other, g, episodes=1, alpha=a)["nested_value"]
        rows.append(
            {
                "alpha": a,
                "path": "crosses" if crosses else "detours",
                "p_fall": float(ev["fall"]),
                "nested_value": float(ev["nested_value"]),
                "margin": float(ev["nested_value"] - v_other),
            }
        )
    return rows


#: the premium_head.py variants equal to a recipe's method (aliases: one row per seed and
#: training start noise); rows without ``train_start_noise`` trained on the env's 0.25 m
RECIPE_VARIANTS = {
    "firl": {"firl", "rff4_w10_ent03", "rff4_w10_ent03_st15"},
    "ppo_finsler": {"ppo_finsler", "ppo_finsler_st15"},
    # a control, never a method: the recipe with the env's own fall law as its event head
    "oracle": {"st15_oracle"},
}
#: the training start half-width of the task's recipe (since 2026-12-24) and of the rows before
SPREAD, BEFORE = 1.5, 0.25
#: (method, training start noise) -> label, colour, x offset in the figure
ARMS = {
    ("firl", SPREAD): ("FiRL, the recipe (starts +-1.5 m)", "tab:red", 1.0),
    ("firl", BEFORE): ("FiRL, starts +-0.25 m (before 2026-12-24)", "tab:orange", 1.06),
    ("ppo_finsler", SPREAD): ("ppo_finsler, starts +-1.5 m", "tab:blue", 1.0),
    ("ppo_finsler", BEFORE): ("ppo_finsler, starts +-0.25 m (before)", "tab:cyan", 1.0),
    ("oracle", SPREAD): ("control: the recipe, the env's fall law as head", "black", 0.94),
}


def _variant_start_noise(variant: str) -> float:
    """The training start noise of a row written before rows recorded it: the one the variant
    sets (``task.train_env_kwargs.start_noise``), else the env's 0.25 m (those rows predate
    the task's spread starts)."""
    from premium_head import VARIANTS

    for o in VARIANTS.get(variant, []):
        key, _, value = o.lstrip("+").partition("=")
        if key == "task.train_env_kwargs.start_noise":
            return float(value)
    return BEFORE


#: the recipe's budget on this task (4x the demo PRESET's) and the longer ones of the budget table
FRAMES = 491520
BUDGETS = (FRAMES, 2 * FRAMES, 4 * FRAMES)
#: a run "detours" when at most 4 of its 300 evaluation episodes fall
DETOUR_FALL = 0.0134


def learned(runs: Path, frames: int = FRAMES) -> dict:
    """``{(method, start noise, alpha): [run rows]}`` of the premium_head.py runs at ``frames``
    (the recipe's budget by default; ppo_finsler's alpha: ``None``, it has none), one row per
    seed, seeds in order."""
    out: dict = {}
    for line in runs.read_text().splitlines():
        r = json.loads(line)
        if r["frames"] != frames or r["task"] != "DirectionalTerrain-contour":
            continue
        noise = float(r.get("train_start_noise", _variant_start_noise(r["variant"])))
        for m, names in RECIPE_VARIANTS.items():
            if r["variant"] in names:
                al = None if m == "ppo_finsler" else r["alpha"]
                out.setdefault((m, noise, al), {})[r["seed"]] = r
    return {k: [v[s] for s in sorted(v)] for k, v in out.items()}


def _stats(rows: list[dict], key: str) -> tuple[float, float]:
    xs = [r[key] for r in rows]
    return statistics.mean(xs), (statistics.stdev(xs) if len(xs) > 1 else 0.0)


def _cells(rows: list[dict]) -> str:
    fm, fs = _stats(rows, "fall_rate")
    sm, ss = _stats(rows, "success_rate")
    ok = sum(r["success_rate"] >= 0.9 for r in rows)
    per = ", ".join(f"{r['fall_rate']:.3f}" for r in rows)
    seeds = ", ".join(str(r["seed"]) for r in rows)
    return f"{fm:.3f} ± {fs:.3f} | {sm:.3f} ± {ss:.3f} | {ok} of {len(rows)} | {seeds} | {per}"


def budget_table(runs: Path, ex: list[dict]) -> str:
    """Markdown: FiRL on the recipe's starts at each alpha and budget of :data:`BUDGETS` that
    has runs: the mean fall, the seeds that detour (fall <= 4 of 300) and the fall per seed."""
    by = {f: learned(runs, f) for f in BUDGETS}
    lines = [
        "| alpha | exact optimum | margin | frames | seeds | mean fall | seeds that detour | fall per seed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for e in ex:
        for f in BUDGETS:
            rows = by[f].get(("firl", SPREAD, e["alpha"]), [])
            if not rows:
                continue
            det = sum(r["fall_rate"] <= DETOUR_FALL for r in rows)
            per = ", ".join(f"{r['seed']}: {r['fall_rate']:.3f}" for r in rows)
            lines.append(
                f"| {e['alpha']:g} | {e['path']} | {e['margin']:.3f} | {f:,} | {len(rows)} | "
                f"{_stats(rows, 'fall_rate')[0]:.3f} | {det} of {len(rows)} | {per} |"
            )
    for f in BUDGETS:  # the baseline at the same budgets (it has no alpha)
        rows = by[f].get(("ppo_finsler", SPREAD, None), [])
        if rows:
            det = sum(r["fall_rate"] <= DETOUR_FALL for r in rows)
            per = ", ".join(f"{r['seed']}: {r['fall_rate']:.3f}" for r in rows)
            lines.append(
                f"| ppo_finsler | | | {f:,} | {len(rows)} | {_stats(rows, 'fall_rate')[0]:.3f} | "
                f"{det} of {len(rows)} | {per} |"
            )
    return "\n".join(lines)


def head_table(runs: Path, frames: int = FRAMES) -> str:
    """Markdown: the event head against the truth at the pairs the trained policies visit, per
    alpha, for FiRL on the recipe's starts at ``frames``, split by the path each run takes. From
    each row's deterministic probe (``premium_head.py``: 128 robots x 200 steps): ``p_hat`` over
    the truth (``slip_prob`` = 0.01) at the pairs whose next position is in the slip disc, the
    runs within 30% of it, the runs whose 99th percentile of ``p_hat`` 1 m or more outside the
    disc is below 0.001, and the runs whose ``|kappa|`` on pairs with truth 0 stays within 1% of
    the mean ``|r|``."""
    got = learned(runs, frames)
    lines = [
        "| alpha | path | runs | inside pairs per run | p_hat / truth inside, per seed | within 30% | outside p99 < 0.001 | kappa (truth 0) <= 1% of abs(r) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for al in ALPHAS:
        rows = [r for r in got.get(("firl", SPREAD, al), []) if "probe" in r]
        for path, keep in (("crosses", False), ("detours", True)):
            sel = [r for r in rows if (r["fall_rate"] <= DETOUR_FALL) is keep]
            if not sel:
                continue
            det = [r["probe"]["det"] for r in sel]
            ratio = [d.get("p_inside_ratio") for d in det]
            per = ", ".join(
                f"{r['seed']}: {'-' if x is None else f'{x:.2f}'}" for r, x in zip(sel, ratio)
            )
            inside = sorted(d["inside_pairs"] for d in det)
            within = sum(x is not None and 0.7 <= x <= 1.3 for x in ratio)
            far = sum(d["far_p99"] < 1e-3 for d in det)
            kdet = sum(d["kappa_det_over_reward"] <= 0.01 for d in det)
            n = len(sel)
            lines.append(
                f"| {al:g} | {path} | {n} | {inside[0]}-{inside[-1]} | {per} | {within} of {n} | "
                f"{far} of {n} | {kdet} of {n} |"
            )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default=str(ROOT / "docs" / "premium_head_runs.jsonl"))
    a = ap.parse_args()
    torch.set_num_threads(1)
    ex = exact()
    got = learned(Path(a.runs))
    with open(ROOT / "docs" / "contour_alpha.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["method", "train_start_noise", "alpha", "seed", "frames", "success_rate", "fall_rate"]
        )
        for (m, n, al), rows in sorted(
            got.items(), key=lambda kv: (kv[0][0], -kv[0][1], -(kv[0][2] or 0))
        ):
            for r in rows:
                w.writerow([m, n, al, r["seed"], r["frames"], r["success_rate"], r["fall_rate"]])
    print(
        "| alpha | exact optimum | its P(fall) | margin over the other path | learner | training starts | fall (mean ± std) | success | seeds with success >= 0.9 | seeds | fall per seed |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for e in ex:
        for n in (SPREAD, BEFORE):
            rows = got.get(("firl", n, e["alpha"]), [])
            cells = _cells(rows) if rows else "not run | | | |"
            print(
                f"| {e['alpha']:g} | {e['path']} | {e['p_fall']:.3f} | {e['margin']:.3f} | firl | +-{n:g} m | {cells} |"
            )
    for n in (SPREAD, BEFORE):
        rows = got.get(("ppo_finsler", n, None), [])
        if rows:
            print(f"| any | | | | ppo_finsler | +-{n:g} m | {_cells(rows)} |")
    for e in ex:
        rows = got.get(("oracle", SPREAD, e["alpha"]), [])
        if rows:
            print(
                f"| {e['alpha']:g} | {e['path']} | {e['p_fall']:.3f} | {e['margin']:.3f} | "
                f"control: the env's fall law as head | +-{SPREAD:g} m | {_cells(rows)} |"
            )
    print("\nFiRL on the recipe's starts at longer budgets:\n")
    print(budget_table(Path(a.runs), ex))
    lo, hi, m_lo, m_hi = exact_switch()
    print(
        f"\nThe exact optimum detours at alpha {lo:.4g} (margin {m_lo:.3f}) and crosses at "
        f"{hi:.4g} (margin {m_hi:.3f}).\n"
    )
    print("The event head at the visited pairs, at the recipe's budget:\n")
    print(head_table(Path(a.runs)))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    long = learned(Path(a.runs), BUDGETS[-1])
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.4))
    xs = [e["alpha"] for e in ex]
    for ax in (axes[0], axes[2]):
        ax.plot(xs, [e["p_fall"] for e in ex], "k--o", label="exact nested optimum (lattice)")
    for ax, key, name, runs_at in (
        (axes[0], "fall_rate", f"fall rate, {FRAMES:,} frames (the recipe)", got),
        (axes[1], "success_rate", f"success, {FRAMES:,} frames (the recipe)", got),
        (axes[2], "fall_rate", f"fall rate, {BUDGETS[-1]:,} frames (4x)", long),
    ):
        for (m, n), (label, color, dx) in ARMS.items():
            if runs_at is long and n != SPREAD:
                continue
            if m == "ppo_finsler":
                pf = runs_at.get((m, n, None), [])
                if pf:
                    ls = ":" if n == SPREAD else "-."
                    ax.axhline(_stats(pf, key)[0], color=color, ls=ls, label=f"{label} (mean)")
                continue
            for al in xs:
                rows = runs_at.get((m, n, al), [])
                if rows:
                    ax.scatter(
                        [al * dx] * len(rows), [r[key] for r in rows], color=color, alpha=0.5, s=18
                    )
            done = [al for al in xs if runs_at.get((m, n, al))]
            if done:
                ax.plot(
                    [al * dx for al in done],
                    [_stats(runs_at[(m, n, al)], key)[0] for al in done],
                    "-",
                    color=color,
                    label=f"{label} (seeds, mean)",
                )
        ax.set_xlabel("alpha (CVaR level)")
        ax.set_title(name, fontsize=9)
        ax.set_ylabel(key.replace("_rate", ""))
        ax.set_xscale("log")
        ax.set_xticks(xs, [f"{x:g}" for x in xs])
        ax.grid(alpha=0.3)
    for e in ex:
        axes[0].annotate(
            f"{e['path']}\nmargin {e['margin']:.2f}",
            (e["alpha"], e["p_fall"]),
            fontsize=7,
            xytext=(-62, -22) if e["alpha"] == 0.75 else (3, 6),
            textcoords="offset points",
        )
    models = ROOT / "docs" / "contour_switch_models.csv"
    if models.exists():  # studies/contour_switch_models.py: the switch over lattice models
        with open(models) as f:
            mids = [
                0.5 * (float(r["detours_at"]) + float(r["crosses_at"]))
                for r in csv.DictReader(f)
                if r["crosses_at"]
            ]
        for ax in axes:
            ax.axvspan(
                min(mids),
                max(mids),
                color="0.5",
                alpha=0.15,
                label=f"exact switch over {len(mids)} lattice models",
            )
    for ax in axes:
        ax.legend(fontsize=6)
    fig.suptitle(
        "DirectionalTerrain-contour: the alpha you set, the falls you get (300 deterministic episodes per seed)"
    )
    fig.tight_layout()
    (ROOT / "docs" / "img").mkdir(parents=True, exist_ok=True)
    fig.savefig(ROOT / "docs" / "img" / "contour_alpha.png", dpi=110)


if __name__ == "__main__":
    main()
