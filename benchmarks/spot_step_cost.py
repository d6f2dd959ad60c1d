r"""What a Spot step costs, and what the quadruped row's training budgets cost on this machine.

Two measurements, each against SlopedHopper-12 in the same run (the figure the project already
quotes), so the ratio holds when the host's speed drifts:

1. **env steps/s inside TorchRL**: ``make_env(task, num_envs=N)`` stepped the way a collector
   steps it (``step_and_maybe_reset``, random actions), for ``N`` = the task recipe's
   ``num_envs`` and ``--num-envs`` (default 16 and 64);
2. **training frames/s**: ``firl train method=<m> task=<task>`` on the default (fast) path for
   ``--iterations`` iterations of the recipe's 2,048 frames, the median ``fps`` of the
   overlapped iterations (the second on); from it, the wall time of 1M, 5M and 20M frames.

Writes ``docs/bench_spot_step_cost.md``.

::

    ../shared/tools/cpu-guard -- python benchmarks/spot_step_cost.py [--tasks SpotRamp ...]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
BUDGETS = (1_000_000, 5_000_000, 20_000_000)
BASELINE = "SlopedHopper-12"


def env_rate(task: str, num_envs: int, seconds: float) -> float:
    """env steps/s of ``make_env(task, num_envs)`` stepped as a collector steps it."""
    from firl_torchrl.envs import make_env

    env = make_env(task, num_envs=num_envs, seed=0)
    td = env.reset()
    steps = 0
    td["action"] = env.action_spec.rand()
    _, td = env.step_and_maybe_reset(td)  # warm-up
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        td["action"] = env.action_spec.rand()
        _, td = env.step_and_maybe_reset(td)
        steps += num_envs
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def train_rate(task: str, method: str, iterations: int) -> tuple[float, str]:
    """Median training frames/s over the overlapped iterations of a default-recipe run, and
    what the speed keys resolved to."""
    from firl_torchrl.recipes import compose, train

    with tempfile.TemporaryDirectory() as tmp:
        cfg = compose(
            [
                f"method={method}",
                f"task={task}",
                f"run_dir={tmp}/run",
                "progress=false",
                f"collector.total_frames={iterations * 2048}",
            ]
        )
        result = train(cfg)
        saved = (Path(tmp) / "run" / "config.yaml").read_text()
    fps = [row["fps"] for row in result.history[1:]]
    overlapped = "sync: false" in saved
    return statistics.median(fps), "overlapped" if overlapped else "collect-then-update"


def _hours(frames: int, fps: float) -> str:
    s = frames / fps
    return f"{s / 60:.0f} min" if s < 3600 else f"{s / 3600:.1f} h"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", nargs="*", default=["SpotRamp"])
    p.add_argument("--num-envs", type=int, nargs="*", default=[16, 64])
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--iterations", type=int, default=24)
    p.add_argument("--method", default="ppo")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_spot_step_cost.md")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    from firl_torchrl.recipes import compose

    load0 = os.getloadavg()
    lines = [
        "# What a Spot step costs",
        "",
        f"Written by `benchmarks/spot_step_cost.py` (`--seconds {a.seconds} --iterations "
        f"{a.iterations} --method {a.method}`); {os.cpu_count()} cores, torch threads 1; "
        f"load average at start {load0[0]:.2f}. Every figure beside {BASELINE}'s in the same "
        "run: compare the ratios, the host drifts.",
        "",
        "## env steps/s inside TorchRL (`make_env(num_envs=N)`, random actions)",
        "",
        "| task | N | env steps/s | / SlopedHopper-12 at the same N |",
        "|---|---:|---:|---:|",
    ]
    for task in a.tasks:
        recipe_n = int(compose([f"task={task}"]).task.num_envs)
        for n in dict.fromkeys([recipe_n, *a.num_envs]):
            r = env_rate(task, n, a.seconds)
            base = env_rate(BASELINE, n, a.seconds)
            mark = " (the recipe's)" if n == recipe_n else ""
            lines.append(f"| {task} | {n}{mark} | {r:,.0f} | {r / base:.2f} ({base:,.0f}) |")
            print(lines[-1], flush=True)
    lines += [
        "",
        f"## training frames/s, `firl train method={a.method}` on the default path",
        "",
        f"| task | frames/s (median, iterations 2-{a.iterations}) | path | 1M frames | 5M | 20M |",
        "|---|---:|---|---:|---:|---:|",
    ]
    for task in [*a.tasks, BASELINE]:
        fps, path = train_rate(task, a.method, a.iterations)
        cells = " | ".join(_hours(b, fps) for b in BUDGETS)
        lines.append(f"| {task} | {fps:,.0f} | {path} | {cells} |")
        print(lines[-1], flush=True)
    load1 = os.getloadavg()
    lines += [
        "",
        f"Load average at the end {load1[0]:.2f}. The wall times are this machine's 2 cores at "
        "that rate; a bigger machine's collector workers (`collector.num_workers`) and the Ray "
        "backend divide the collection part.",
    ]
    a.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
