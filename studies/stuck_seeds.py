"""Stuck seeds: how often each method's training seed never reaches the goal, on two parameter sets.

Learning can fail: a shaped learner on DirectionalTerrain may settle in a trap (standing still,
worth exactly 0 under every objective) instead of the exact optimum. Three seeds hide that, so
this benchmark trains every method of the demo (``firl_torchrl.recipes.demo.METHODS``) on
training seeds 0-9 at the demo's budget (``demo.PRESET``), evaluates each run on ``--episodes``
episodes and counts, per method, the seeds that succeed in fewer than 5% of their episodes
(``compare.REACH_MIN``). It does so on today's parameters (``new``: the task recipe's) and on
the previous ones (``old``: gamma 0.99 per step, progress weight 1, cost_coef 0.005 per step,
CPPO threshold 30), whose exact shaped optimum beat standing still by 1.16 only
(docs/terrain_exact.md).

    .venv/bin/python studies/stuck_seeds.py [--params new,old] [--methods ppo,firl]
        [--seeds 0-9] [--episodes 300] [--jobs 2] [--report]

Each run's evaluation is saved as it finishes (``results/stuck_seeds/<params>/<method>-seed<k>.pt``,
not tracked), so a killed benchmark resumes where it stopped and a finished run is skipped (delete
its file to rerun it, e.g. after a method changes). Each (parameter set, method) then has
``docs/stuck_seeds/<params>-<method>.csv`` (per seed) and ``...-<method>-pooled.csv`` (the pooled
intervals); ``--report`` rewrites ``docs/stuck_seeds.md`` from those CSVs without training.
"""

from __future__ import annotations

import argparse
import csv
import math
import multiprocessing as mp
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import torch
from tqdm.auto import tqdm

from firl_torchrl.evaluation import comparison_table
from firl_torchrl.recipes.compare import REACH_MIN, pooled_intervals, run_one, summary_rows
from firl_torchrl.recipes.demo import METHODS, PRESET

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "stuck_seeds"
RUNS = ROOT / "results" / "stuck_seeds"
#: the parameter sets: name -> (hydra overrides on top of the task recipe, description)
PARAMS = {
    "new": ((), "today's: gamma 0.9975 per step, progress weight 3, cost_coef 0.009 per step"),
    "old": (
        (
            "task.gamma=0.99",
            "task.cost_coef=0.005",
            "+task.env_kwargs.progress_weight=1.0",
            "task.cvar_return_threshold=30.0",
        ),
        "previous: gamma 0.99 per step, progress weight 1, cost_coef 0.005 per step",
    ),
}


def parse_seeds(text: str) -> list[int]:
    """``"0-9"`` or ``"0,3,5"`` -> a list of seeds."""
    if "-" in text:
        lo, hi = (int(v) for v in text.split("-"))
        return list(range(lo, hi + 1))
    return [int(v) for v in text.split(",")]


def _write(path: Path, rows: list[dict]) -> None:
    cols = list(dict.fromkeys(k for r in rows for k in r))
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(
                {k: (" ".join(map(str, v)) if isinstance(v, list) else v) for k, v in r.items()}
            )


def _read(path: Path) -> list[dict]:
    with open(path, encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _run_file(params: str, method: str, seed: int) -> Path:
    return RUNS / params / f"{method}-seed{seed}.pt"


def run(
    params_list: list[str], methods: list[str], seeds: list[int], episodes: int, jobs: int
) -> None:
    """Train and evaluate every (parameter set, method, seed) not yet done, ``jobs`` at a time
    (``compare.run_one``, the demo's runs), saving each run's evaluation as it finishes
    (``results/stuck_seeds/<params>/<method>-seed<k>.pt``): a killed benchmark resumes where
    it stopped. The CSVs and the page are rewritten after every run."""
    todo = [
        (p, m, s)
        for p in params_list
        for m in methods
        for s in seeds
        if not _run_file(p, m, s).is_file()
    ]
    print(
        f"{len(todo)} runs to do ({len(params_list) * len(methods) * len(seeds) - len(todo)} done)"
    )
    bar = tqdm(total=len(todo), unit="run", desc="stuck seeds")
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = {}
        for p, m, s in todo:
            out = RUNS / p
            args = ("DirectionalTerrain", m, s, [*PRESET, *PARAMS[p][0]], str(out), episodes)
            futures[pool.submit(run_one, *args)] = (p, m, s)
        t0 = time.perf_counter()
        for fut in as_completed(futures):
            p, m, s = futures[fut]
            res = fut.result()
            keep = {k: res[k] for k in ("method", "seed", "eval", "path_counts")}
            keep["minutes"] = (time.perf_counter() - t0) / 60
            _run_file(p, m, s).parent.mkdir(parents=True, exist_ok=True)
            torch.save(keep, _run_file(p, m, s))
            sub = res["eval"]["deterministic"]
            bar.write(f"{p} {m} seed {s}: success {float(sub['success_rate'].mean()):.3f}")
            bar.update(1)
            tabulate()
            write_page()
    bar.close()


def tabulate() -> None:
    """Per (parameter set, method): the per-seed rows and the pooled intervals, from the saved
    runs, to ``docs/stuck_seeds/<params>-<method>[-pooled].csv``."""
    for params in PARAMS:
        found: dict[str, list[dict]] = {}
        for f in sorted((RUNS / params).glob("*-seed*.pt")):
            r = torch.load(f, weights_only=False)
            found.setdefault(r["method"], []).append(r)
        for m, results in found.items():
            results.sort(key=lambda r: r["seed"])
            per_seed = comparison_table(
                {m: [r["eval"] for r in results]}, baseline=m, per_seed=True
            )
            for row, r in zip(per_seed, results):
                row["seed"] = r["seed"]
                row.update(r["path_counts"])
            pooled = summary_rows(per_seed, [m], pooled_intervals(results, [m]))
            _write(DATA / f"{params}-{m}.csv", per_seed)
            _write(DATA / f"{params}-{m}-pooled.csv", pooled)


#: the previous parameters' counts as measured before this benchmark existed (2026-12-16, the
#: same code as today's ``old`` set, training seeds 0-9 at the demo's budget, 1,000 episodes,
#: a seed counted when it reached the goal in *no* episode; README of commit 54fbf32): shown
#: until ``--params old`` has run here
PREVIOUS = (
    "| method | stuck seeds (no episode reaches the goal) | success of the others |\n"
    "|---|---|---|\n"
    "| ppo | 0 of 10 | 0.83-0.93 |\n"
    "| ppo_finsler | 4 of 10 (3, 4, 6, 8) | 0.83-0.92 |\n"
    "| cvar_ppo | not measured | |\n"
    "| dist_ppo | 1 of 10 (7; 4 and 6 under 0.10) | 0.82-0.93 |\n"
    "| firl (the one-step learner, now firl_nested) | 9 of 10 (only seed 0 moves) | |\n"
    "| firl_nested, alpha = 1 | 10 of 10 | |"
)


def _f(row: dict, key: str) -> float:
    v = row.get(key, "")
    return float(v) if v not in ("", None) else math.nan


def report() -> str:
    """docs/stuck_seeds.md from the CSVs under docs/stuck_seeds/."""
    lines = [
        "# Stuck seeds on DirectionalTerrain: every method, training seeds 0-9",
        "",
        "Written by `studies/stuck_seeds.py` (`--report` rewrites this page from the CSVs in",
        "`docs/stuck_seeds/`). Each method trains on every seed at the demo's budget",
        "(`firl_torchrl.recipes.demo.PRESET`, 122,880 frames) and is evaluated deterministically.",
        f"A seed is **stuck** when it succeeds in fewer than {REACH_MIN:.0%} of its episodes",
        "(it stood still or failed, a trap). Success, fall and CVaR_0.1 cost are pooled over the",
        "seeds' episodes with 95% intervals (Wilson; percentile bootstrap for the CVaR);",
        "slip-region paths: of 100 deterministic paths per seed, those entering the slip region",
        "(the lattice's classifier). The exact optima of each objective are in",
        "docs/terrain_exact.md. Numbers are from one machine: training is bit-reproducible on",
        "one machine, not across CPUs.",
        "",
    ]
    for params, (_, desc) in PARAMS.items():
        files = sorted(
            p for p in DATA.glob(f"{params}-*.csv") if not p.name.endswith("-pooled.csv")
        )
        if not files:
            if params == "old":
                lines += [
                    f"## old: {desc}",
                    "",
                    "Not re-run by this benchmark yet (`--params old`); the counts measured on",
                    "2026-12-16 with the same code and budget, 1,000 episodes per run, a seed",
                    "counted when it reached the goal in no episode:",
                    "",
                    PREVIOUS,
                    "",
                ]
            continue
        lines += [
            f"## {params}: {desc}",
            "",
            "| method | stuck seeds | success (pooled) | fall (pooled) | CVaR_0.1 cost (pooled) "
            "| slip-region paths | success per seed |",
            "|---|---|---|---|---|---|---|",
        ]
        order = {m: i for i, m in enumerate(METHODS)}
        per_method = {}
        for p in files:
            m = p.stem[len(params) + 1 :]
            per_method[m] = (_read(p), _read(p.with_name(p.stem + "-pooled.csv"))[0])
        for m in sorted(per_method, key=lambda k: order.get(k, 99)):
            seeds, pooled = per_method[m]
            succ = [_f(r, "success_rate") for r in sorted(seeds, key=lambda r: int(r["seed"]))]
            stuck = [int(r["seed"]) for r in seeds if _f(r, "success_rate") < REACH_MIN]

            def ci(key: str, row: dict = pooled) -> str:
                return (
                    f"{_f(row, key + '_pooled'):.3f} [{_f(row, key + '_ci_low'):.3f}, "
                    f"{_f(row, key + '_ci_high'):.3f}]"
                )

            slip = sum(int(r.get("slip_paths") or 0) for r in seeds)
            paths = sum(int(r.get("paths") or 0) for r in seeds)
            stuck_txt = f"{len(stuck)} of {len(seeds)}" + (
                f" ({', '.join(map(str, stuck))})" if stuck else ""
            )
            lines.append(
                f"| {m} | {stuck_txt} | {ci('success_rate')} | {ci('fall_rate')} | "
                f"{ci('cvar_cost')} | {slip} of {paths} | {' '.join(f'{v:.2f}' for v in succ)} |"
            )
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--params", default="new,old", help="comma-separated: new, old")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--report", action="store_true", help="only rewrite docs/stuck_seeds.md")
    args = ap.parse_args()
    torch.set_num_threads(1)
    if not args.report:
        params = args.params.split(",")
        for p in params:
            if p not in PARAMS:
                raise SystemExit(f"--params: unknown {p!r}; choose from {', '.join(PARAMS)}")
        run(params, args.methods.split(","), parse_seeds(args.seeds), args.episodes, args.jobs)
    tabulate()
    print(write_page())


def write_page() -> str:
    page = report()
    (ROOT / "docs" / "stuck_seeds.md").write_text(page + "\n", encoding="utf-8")
    return page


if __name__ == "__main__":
    main()
