"""FiRL against PPO+Finsler on the continuous DirectionalTerrain-contour (issue 9's last claim).

On the lattice model the exact optima of the Finsler-shaped reward disagree
(``docs/contour_exact.md``): the mean optimum crosses the slip disc, the nested-CVaR_0.1
optimum detours below it, tangent to its edge. This script trains ``ppo_finsler`` (the mean)
and ``firl`` (the nested CVaR_0.1) on the continuous task with ``firl compare`` (3 seeds, the
demo preset at a stated budget, ``--episodes`` evaluation episodes per seed on shared
evaluation seeds), then reads every run back and measures

* success and falls per seed, with Wilson 95% intervals (binomial, ``--episodes`` episodes);
* where the deterministic paths go: the closest approach of each path to the disc centre
  (``< 1 m``: it enters the disc) over 16 deterministic episodes, and the share that enters;

and writes ``docs/contour_continuous.md`` and ``docs/img/contour_continuous_paths.png`` (plan
view, every seed). ``--reuse`` reads a finished ``firl compare`` folder instead of training.

``python studies/contour_continuous.py [--frames 983040] [--episodes 300]
[--out results/contour] [--reuse]``
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import torch

from firl_torchrl import plots
from firl_torchrl.cli import main as cli_main
from firl_torchrl.recipes.compare import load_actor, rollout_paths
from firl_torchrl.recipes.demo import PRESET

TASK = "DirectionalTerrain-contour"
METHODS = ("ppo_finsler", "firl")
SEEDS = (0, 1, 2)
DISC, RADIUS = (4.0, 0.0), 1.0


def wilson(p: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``p`` from ``n`` trials."""
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=983_040)
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--out", default="results/contour")
    parser.add_argument("--reuse", action="store_true")
    parser.add_argument("--docs", default="docs")
    args = parser.parse_args()
    out = Path(args.out)
    preset = [p for p in PRESET if not p.startswith("collector.total_frames")]
    if not args.reuse:
        cli_main(
            [
                "compare",
                f"task={TASK}",
                f"methods=[{','.join(METHODS)}]",
                f"seeds=[{','.join(map(str, SEEDS))}]",
                f"episodes={args.episodes}",
                "jobs=2",
                f"out={out}",
                f"runs_root={out / 'runs'}",
                *preset,
                f"collector.total_frames={args.frames}",
            ]
        )
    with open(out / "runs.csv", newline="") as f:
        runs = list(csv.DictReader(f))
    torch.manual_seed(0)
    lines = [
        f"# {TASK}: firl against ppo_finsler on the continuous task",
        "",
        f"Written by `studies/contour_continuous.py` from `firl compare task={TASK} "
        f"methods=[{','.join(METHODS)}] seeds=[0,1,2] episodes={args.episodes}` with the demo "
        f"preset and collector.total_frames={args.frames} per run. Success and falls: "
        f"{args.episodes} evaluation episodes per seed (Wilson 95% intervals). Paths: 16 "
        "deterministic episodes per seed; `min dist` is the closest approach to the slip "
        f"disc's centre {DISC} (radius {RADIUS} m: below it the path enters the disc).",
        "",
        "| method | seed | success [95% CI] | falls [95% CI] | paths entering the disc | "
        "min dist to disc centre (median) |",
        "|---|---|---|---|---|---|",
    ]
    paths: dict[str, dict[int, list[torch.Tensor]]] = {m: {} for m in METHODS}
    for row in runs:
        m, seed = row["method"], int(row["seed"])
        actor, cfg = load_actor(out / "runs" / f"{m}-seed{seed}")
        ps = rollout_paths(
            actor,
            cfg,
            episodes=16,
            max_steps=int(cfg.task.get("horizon", 400) or 400),
            seed=10_000 + seed,
        )
        paths[m][seed] = ps
        dmin = torch.tensor(
            [float(torch.hypot(p[:, 0] - DISC[0], p[:, 1] - DISC[1]).min()) for p in ps]
        )
        n = args.episodes
        s, fl = float(row["success_rate"]), float(row["fall_rate"])
        sl, sh = wilson(s, n)
        fl_lo, fl_hi = wilson(fl, n)
        lines.append(
            f"| {m} | {seed} | {s:.3f} [{sl:.3f}, {sh:.3f}] | {fl:.3f} [{fl_lo:.3f}, {fl_hi:.3f}] "
            f"| {int((dmin < RADIUS).sum())}/16 | {float(dmin.median()):.2f} m |"
        )
    docs = Path(args.docs)
    img = plots.trajectories(paths, docs / "img" / "contour_continuous_paths.png", task=TASK)
    lines += ["", f"![paths](img/{img.name})", ""]
    (docs / "contour_continuous.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
