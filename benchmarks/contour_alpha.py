"""The risk level you set against the risk you get: FiRL on DirectionalTerrain-contour.

For each CVaR level ``alpha`` of ``--alphas``:

* **exact**: the nested CVaR_alpha optimum of the contour lattice (shaped reward, the model of
  ``firl_torchrl.exact.directional_lattice``, solved by ``TabularMDP.solve``): its P(fall), its
  path (crosses the slip disc or detours) and its margin over the other path: its nested value
  minus the nested value (at the same alpha) of the optimum of the other path's objective
  (the mean optimum crosses, the nested CVaR_0.1 optimum detours). A margin is therefore an
  upper bound on the margin over every policy of the other path;
* **learned**: the runs of ``benchmarks/premium_head.py`` (``method=firl`` at that alpha, one
  row per training seed in ``--runs``) and ``ppo_finsler``'s: fall rate and success of 300
  deterministic evaluation episodes per seed, their mean and spread over seeds.

Writes ``docs/contour_alpha.csv`` (every learned run), ``docs/img/contour_alpha.png`` and
prints the markdown table for docs/risk.md.

    python benchmarks/contour_alpha.py [--runs results/premium-head/runs.jsonl] [--variant V]

``--variant``: the comma-separated premium_head.py variants that equal the ``method=firl``
recipe (:data:`RECIPE_VARIANTS`: ``firl`` and its explicit twin ``rff4_w10_ent03``; a seed run
under both is the same run); ``--also``: one more variant drawn beside it (default
``rff4_w10_ent05``, the entropy bonus 0.05 that was measured and not adopted).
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
sys.path.insert(0, str(ROOT / "benchmarks"))
from directional_exact import path_stats  # noqa: E402
from firl_torchrl.exact.directional_lattice import directional_lattice  # noqa: E402

ALPHAS = (1.0, 0.75, 0.5, 0.25, 0.1)


def exact(alphas=ALPHAS, cell: float = 0.25) -> list[dict]:
    """The lattice optimum of each alpha, its path and its margin over the other path."""
    mdp = directional_lattice(cell=cell, speed=2.0, connectivity=8, reward="shaped")
    mdp.info["cell"] = cell
    g = mdp.info["gamma"]
    sols = {a: mdp.solve(g, a, tol=1e-9) for a in sorted(set(alphas) | {1.0, 0.1})}
    rows = []
    for a in alphas:
        res = sols[a]
        ev = mdp.evaluate(res, g, episodes=1, alpha=a)
        dmin = path_stats(mdp, mdp.most_likely_path(res))[2]
        crosses = dmin < mdp.info["slip_radius"] - 1e-9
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


#: the premium_head.py variants equal to the method=firl recipe (entropy bonus 0.03)
RECIPE_VARIANTS = "firl,rff4_w10_ent03"


def learned(runs: Path, variants: str, also: str = "") -> dict:
    """``{(method, alpha): [run rows]}`` of the premium_head.py runs at the default budget:
    method ``firl`` for ``variants`` (aliases of one recipe: one row per seed), ``also`` for
    the extra variant, ``ppo_finsler``."""
    names = set(variants.split(","))
    out: dict = {}
    for line in runs.read_text().splitlines():
        r = json.loads(line)
        if r["frames"] != 491520 or r["task"] != "DirectionalTerrain-contour":
            continue
        if r["variant"] == "ppo_finsler":
            out.setdefault(("ppo_finsler", None), {})[r["seed"]] = r
        elif r["variant"] in names:
            out.setdefault(("firl", r["alpha"]), {})[r["seed"]] = r
        elif also and r["variant"] == also:
            out.setdefault((also, r["alpha"]), {})[r["seed"]] = r
    return {k: [v[s] for s in sorted(v)] for k, v in out.items()}


def _stats(rows: list[dict], key: str) -> tuple[float, float]:
    xs = [r[key] for r in rows]
    return statistics.mean(xs), (statistics.stdev(xs) if len(xs) > 1 else 0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default=str(ROOT / "docs" / "premium_head_runs.jsonl"))
    ap.add_argument("--variant", default=RECIPE_VARIANTS)
    ap.add_argument("--also", default="rff4_w10_ent05")
    a = ap.parse_args()
    torch.set_num_threads(1)
    ex = exact()
    got = learned(Path(a.runs), a.variant, a.also)
    with open(ROOT / "docs" / "contour_alpha.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "alpha", "seed", "frames", "success_rate", "fall_rate"])
        for (m, al), rows in sorted(got.items(), key=lambda kv: (kv[0][0], -(kv[0][1] or 0))):
            for r in rows:
                w.writerow([m, al, r["seed"], r["frames"], r["success_rate"], r["fall_rate"]])
    print(
        "| alpha | exact optimum | its P(fall) | margin over the other path | learner | fall (mean ± std) | success | seeds with success >= 0.9 | seeds | fall per seed |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for e in ex:
        for m in ("firl", a.also):
            rows = got.get((m, e["alpha"]), [])
            name = "firl" if m == "firl" else f"{m} (not adopted)"
            if rows:
                fm, fs = _stats(rows, "fall_rate")
                sm, ss = _stats(rows, "success_rate")
                ok = sum(r["success_rate"] >= 0.9 for r in rows)
                per = ", ".join(f"{r['fall_rate']:.3f}" for r in rows)
                cells = f"{name} | {fm:.3f} ± {fs:.3f} | {sm:.3f} ± {ss:.3f} | {ok} of {len(rows)} | {', '.join(str(r['seed']) for r in rows)} | {per}"
            elif m == "firl":
                cells = f"{name} | not run | | | |"
            else:
                continue
            print(
                f"| {e['alpha']:g} | {e['path']} | {e['p_fall']:.3f} | {e['margin']:.3f} | {cells} |"
            )
    pf = got.get(("ppo_finsler", None), [])
    if pf:
        fm, fs = _stats(pf, "fall_rate")
        sm, ss = _stats(pf, "success_rate")
        pf_per = ", ".join(f"{r['fall_rate']:.3f}" for r in pf)
        print(
            f"| any | | | | ppo_finsler | {fm:.3f} ± {fs:.3f} | {sm:.3f} ± {ss:.3f} | {sum(r['success_rate'] >= 0.9 for r in pf)} of {len(pf)} | {', '.join(str(r['seed']) for r in pf)} | {pf_per} |"
        )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    xs = [e["alpha"] for e in ex]
    axes[0].plot(xs, [e["p_fall"] for e in ex], "k--o", label="exact nested optimum (lattice)")
    for ax, key, name in (
        (axes[0], "fall_rate", "fall rate"),
        (axes[1], "success_rate", "success"),
    ):
        for m, color, label, dx in (
            ("firl", "tab:red", "FiRL, the recipe (seeds, mean)", 1.0),
            (a.also, "tab:orange", f"{a.also}, not adopted (seeds, mean)", 1.06),
        ):
            for al in xs:
                rows = got.get((m, al), [])
                if rows:
                    ax.scatter(
                        [al * dx] * len(rows), [r[key] for r in rows], color=color, alpha=0.5, s=18
                    )
            done = [al for al in xs if got.get((m, al))]
            if done:
                ax.plot(
                    [al * dx for al in done],
                    [_stats(got[(m, al)], key)[0] for al in done],
                    "-",
                    color=color,
                    label=label,
                )
        if pf:
            ax.axhline(
                _stats(pf, key)[0], color="tab:blue", ls=":", label="ppo_finsler (mean over seeds)"
            )
        ax.set_xlabel("alpha (CVaR level)")
        ax.set_ylabel(name)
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
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7)
    fig.suptitle(
        "DirectionalTerrain-contour: the alpha you set, the falls you get (300 deterministic episodes per seed)"
    )
    fig.tight_layout()
    (ROOT / "docs" / "img").mkdir(parents=True, exist_ok=True)
    fig.savefig(ROOT / "docs" / "img" / "contour_alpha.png", dpi=110)


if __name__ == "__main__":
    main()
