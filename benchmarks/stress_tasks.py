r"""The stress test's tasks in one figure (docs/tasks.md, "The stress test"): one gust trace per
task, and PPO's falls with and without the gusts from the reproduction grids' CSVs.

Left: the along-slope force ``f_t = g x_t`` of one episode (1,000 env steps) of each ``-wind``
task, drawn with the task's own ``Wind`` and env ``dt`` (seed 0). Right: PPO's deterministic
fall rate per task, pooled over the finished seeds of the calm grid (``SlopedHopper-12``, ...)
and of the stress grid (``SlopedHopper-12-wind``, ...), with Wilson 95% intervals; a task
whose runs have not finished is drawn empty and says so.

::

    python benchmarks/stress_tasks.py [--results benchmarks/results] [--out docs/img/stress_tasks.png]
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TASKS = {"Hopper": 12.0, "Walker2d": 5.0, "HalfCheetah": 5.0}


def gust_trace(robot: str, angle: float, steps: int = 1000, seed: int = 0) -> tuple:
    """``(t [s], force [N])`` of one episode of ``Sloped<robot>-<angle>-wind``'s gusts."""
    from firl_torchrl.envs import make_env

    env = make_env(f"Sloped{robot}-{angle:g}-wind", num_envs=1, seed=seed)
    wind, dt = env.base_env.wind, env.base_env.dt
    env.close()
    rng = np.random.default_rng(seed)
    x = wind.initial(rng)
    force = []
    for _ in range(steps):
        force.append(wind.force(x))
        x = wind.advance(x, dt, rng)
    return np.arange(steps) * dt, np.asarray(force), wind


def pooled_falls(results: Path, label: str, method: str = "ppo") -> tuple[int, int, int]:
    """``(falls, episodes, seeds)`` of the finished runs ``results/<label>/<method>/seed*``
    (each run's deterministic episodes, ``episodes.csv``)."""
    falls = episodes = seeds = 0
    for run in sorted((results / label / method).glob("seed*")):
        if not (run / "metrics.csv").is_file():
            continue
        with open(run / "episodes.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        falls += sum(int(float(r["fall"])) for r in rows)
        episodes += len(rows)
        seeds += 1
    return falls, episodes, seeds


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--results", type=Path, default=ROOT / "benchmarks" / "results")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "stress_tasks.png")
    a = p.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from firl_torchrl.evaluation.intervals import wilson_interval

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6))
    for i, (robot, angle) in enumerate(TASKS.items()):
        t, f, wind = gust_trace(robot, angle, seed=i)
        left.plot(t / t[-1], f, lw=0.8, label=f"{robot} ({wind.gust:.1f} N std, {t[-1]:.0f} s)")
    left.set_xlabel("episode time (fraction of the 1,000-step horizon)")
    left.set_ylabel("along-slope gust force (N)")
    left.set_title("one episode's gusts (seeds 0, 1, 2)", fontsize=9)
    left.legend(fontsize=7)
    width = 0.38
    print("| task | PPO falls, calm | PPO falls, gusts |")
    print("| --- | --- | --- |")
    for i, (robot, angle) in enumerate(TASKS.items()):
        cells = []
        for j, label in enumerate((f"Sloped{robot}-{angle:g}", f"Sloped{robot}-{angle:g}-wind")):
            k, n, s = pooled_falls(a.results, label)
            x = i + (j - 0.5) * width
            if n == 0:
                right.text(x, 0.02, "not run", rotation=90, ha="center", fontsize=7)
                cells.append("not run yet")
                continue
            lo, hi = wilson_interval(k, n)
            rate = k / n
            right.bar(x, rate, width, color=("tab:blue", "tab:orange")[j])
            right.errorbar(x, rate, yerr=[[rate - lo], [hi - rate]], color="k", capsize=3)
            cells.append(f"{rate:.3f} [{lo:.3f}, {hi:.3f}] ({k} of {n}, {s} seeds)")
        print(f"| Sloped{robot}-{angle:g} | {cells[0]} | {cells[1]} |")
    from matplotlib.patches import Patch

    right.legend(
        handles=[
            Patch(color="tab:blue", label="calm (the calm grid)"),
            Patch(color="tab:orange", label="with gusts (-wind, the stress grid)"),
        ],
        fontsize=7,
    )
    right.set_xticks(range(len(TASKS)), [f"{r}-{a:g}" for r, a in TASKS.items()])
    right.set_ylim(0, 1)
    right.set_ylabel("PPO fall rate (deterministic), Wilson 95%")
    right.set_title("PPO's falls, pooled over the finished seeds", fontsize=9)
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=110)
    print(f"\nfigure: {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
