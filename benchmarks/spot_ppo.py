r"""What PPO needs on SpotRamp: one capped run, its learning curve and the rung it reaches.

The training graph is the recipe's (``firl train method=ppo task=SpotRamp``, the default fast
path); the run trains in chunks of ``--every`` iterations, each chunk resuming the run folder
from its checkpoint (``resume=``), and after each chunk the deterministic policy is evaluated
on ``--episodes`` episodes of the evaluation seed (10,000 + the training seed, as ``firl
compare``): distance along the ramp, success and falls against frames. The run stops at
``--hours`` of wall time (training and evaluation together) or at ``--frames``. Resumable: run
the same command again and it goes on from the run folder's checkpoint and the curve's CSV.

At the end it writes the curve (CSV and PNG), a strip of frames of one deterministic episode
(``firl evaluate ... video=``'s renderer) and docs/bench_spot_ppo.md, with the rung the policy
reached, read off the evaluation:

* ``falls`` (under 0.5 m along the ramp, and most episodes end in a fall),
* ``stands`` (under 0.5 m, most episodes without a fall),
* ``walks on the flat`` (0.5-2 m: the flat run-up before the ramp),
* ``climbs part of the ramp`` (beyond 2 m, no success),
* ``reaches the top`` (success in at least one episode).

::

    nice -n 19 python benchmarks/spot_ppo.py [--hours 2] [--every 25] [--episodes 20] \
        [--run benchmarks/results/spot_ppo/SpotRamp-ppo-seed0]
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "benchmarks" / "results" / "spot_ppo" / "SpotRamp-ppo-seed0"
FIELDS = ("iteration", "frames", "wall_s", "distance", "success_rate", "fall_rate", "length")

#: the rungs, in order, and the distance (m along the ramp) that ends each
RUNGS = (
    "falls",
    "stands",
    "walks on the flat",
    "climbs part of the ramp",
    "reaches the top",
)


def rung(distance: float, success: float, fall: float) -> str:
    """The rung of an evaluation (its episodes' means), as the module doc defines it.

    Examples:
        >>> rung(0.1, 0.0, 1.0), rung(0.2, 0.0, 0.0), rung(3.0, 0.0, 0.5), rung(5.0, 0.1, 0.0)
        ('falls', 'stands', 'climbs part of the ramp', 'reaches the top')
    """
    if success > 0:
        return RUNGS[4]
    if distance >= 2.0:
        return RUNGS[3]
    if distance >= 0.5:
        return RUNGS[2]
    return RUNGS[0] if fall > 0.5 else RUNGS[1]


def _evaluate(run: Path, episodes: int) -> dict[str, float]:
    """The deterministic policy's means over ``episodes`` on the run's evaluation seed."""
    from firl_torchrl.recipes.compare import evaluate_checkpoint

    sub = evaluate_checkpoint(run, episodes=episodes)["deterministic"]
    return {k: float(sub[k].mean()) for k in ("success_rate", "fall_rate", "distance", "length")}


def _rows(path: Path) -> list[dict[str, float]]:
    if not path.exists():
        return []
    with path.open() as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def main(argv=None) -> int:
    from firl_torchrl.cli import load_resume_config
    from firl_torchrl.recipes import compose, train

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hours", type=float, default=2.0, help="wall-time cap (training + evaluation)")
    p.add_argument("--frames", type=int, default=20_000_000, help="frame cap")
    p.add_argument("--every", type=int, default=25, help="iterations between evaluations")
    p.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    p.add_argument("--run", type=Path, default=RUN)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    a.run.mkdir(parents=True, exist_ok=True)
    curve = a.run / "curve.csv"
    rows = _rows(curve)
    spent = rows[-1]["wall_s"] if rows else 0.0
    fpb = 2048
    while spent < a.hours * 3600:
        t0 = time.perf_counter()
        done_iters = int(rows[-1]["iteration"]) if rows else 0
        target = done_iters + a.every
        if target * fpb > a.frames:
            break
        common = [f"max_iterations={target}", f"collector.total_frames={a.frames}"]
        if (a.run / "checkpoint.pt").exists():
            cfg = load_resume_config(str(a.run), common)
        else:
            cfg = compose(
                [
                    "method=ppo",
                    "task=SpotRamp",
                    f"seed={a.seed}",
                    f"run_dir={a.run}",
                    "progress=false",
                    *common,
                ]
            )
        res = train(cfg)
        ev = _evaluate(a.run, a.episodes)
        spent += time.perf_counter() - t0
        frames = int(res.history[-1]["frames"])
        row = {"iteration": target, "frames": frames, "wall_s": round(spent, 1), **ev}
        rows.append(row)
        new = not curve.exists()
        with curve.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=FIELDS, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow(row)
        print(
            f"[{spent / 60:.0f} min] {frames:,} frames: distance {ev['distance']:.2f} m, "
            f"success {ev['success_rate']:.2f}, falls {ev['fall_rate']:.2f}, length "
            f"{ev['length']:.0f} -> {rung(ev['distance'], ev['success_rate'], ev['fall_rate'])}",
            flush=True,
        )
    if rows:
        _write(a, rows)
    return 0


def _write(a, rows) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from firl_torchrl.recipes.compare import record_video

    img = ROOT / "docs" / "img"
    frames = [r["frames"] / 1e6 for r in rows]
    fig, ax = plt.subplots(1, 3, figsize=(11, 3.2))
    for axis, key, label in zip(
        ax,
        ("distance", "success_rate", "fall_rate"),
        ("distance along the ramp (m)", "success", "falls"),
    ):
        axis.plot(frames, [r[key] for r in rows], marker="o", ms=3)
        axis.set_xlabel("frames (M)")
        axis.set_ylabel(label)
    fig.suptitle(f"SpotRamp, ppo seed {a.seed}: deterministic policy, {a.episodes} episodes")
    fig.tight_layout()
    fig.savefig(img / "spot_ppo_curve.png", dpi=110)
    plt.close(fig)
    strip = record_video(a.run, img / "spot_ppo_strip.png")
    last = rows[-1]
    r = rung(last["distance"], last["success_rate"], last["fall_rate"])
    table = "\n".join(
        f"| {int(x['frames']):,} | {x['wall_s'] / 60:.0f} | {x['distance']:.2f} | "
        f"{x['success_rate']:.2f} | {x['fall_rate']:.2f} | {x['length']:.0f} |"
        for x in rows
    )
    text = (
        "# What PPO needs on SpotRamp\n\n"
        f"`python benchmarks/spot_ppo.py --hours {a.hours} --every {a.every} --episodes "
        f"{a.episodes}`: `firl train method=ppo task=SpotRamp seed={a.seed}` (the default fast "
        f"path), evaluated every {a.every} iterations (2,048 frames each) with the deterministic "
        f"policy on {a.episodes} episodes of seed {10000 + a.seed}. Load average at the end: "
        f"{', '.join(f'{v:.2f}' for v in os.getloadavg())}.\n\n"
        f"**Rung reached: {r}** (after {int(last['frames']):,} frames, "
        f"{last['wall_s'] / 60:.0f} min).\n\n"
        "![curve](img/spot_ppo_curve.png)\n\n"
        f"![one deterministic episode]({os.path.relpath(strip, ROOT / 'docs')})\n\n"
        "| frames | wall (min) | distance (m) | success | falls | episode length |\n"
        "| ---: | ---: | ---: | ---: | ---: | ---: |\n" + table + "\n"
    )
    (ROOT / "docs" / "bench_spot_ppo.md").write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    sys.exit(main())
