"""Throughput of the class DirectionalTerrain inside TorchRL (random actions), written to docs/.

The env is the class ``DirectionalTerrain`` built directly (without the registry's finishing
transforms) on its default layout, the layout of the task ``DirectionalTerrain-contour`` (the
task ``DirectionalTerrain`` is the seeds' terrain, ``SeedsTerrain``).

Measures env steps per second (batch size x batched steps / wall time) for

* ``env.rollout(T, break_when_any_done=False)`` (auto-reset, stacks the trajectory);
* a ``rand_action`` + ``step_and_maybe_reset`` loop (what collectors run);
* the same loop around ``TransformedEnv(env, Compose(FinslerTransform(), EnergyMeter()))``;

at N=4096 (and a few other sizes), best of ``--repeats`` timed runs after a warm-up, with
``torch.set_num_threads(--threads)``. Run: ``python benchmarks/directional_throughput.py``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import torch
from torchrl.envs import Compose, TransformedEnv

from firl_torchrl.envs.directional import DirectionalTerrain
from firl_torchrl.transforms import EnergyMeter, FinslerTransform


def loop_rate(env, steps: int, repeats: int) -> float:
    td = env.reset()
    for _ in range(10):  # warm-up
        td = env.rand_action(td)
        _, td = env.step_and_maybe_reset(td)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(steps):
            td = env.rand_action(td)
            _, td = env.step_and_maybe_reset(td)
        best = min(best, time.perf_counter() - start)
    return env.batch_size.numel() * steps / best


def rollout_rate(env, steps: int, repeats: int) -> float:
    env.rollout(10, break_when_any_done=False)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        env.rollout(steps, break_when_any_done=False)
        best = min(best, time.perf_counter() - start)
    return env.batch_size.numel() * steps / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--sizes", type=int, nargs="+", default=[256, 1024, 4096, 16384])
    parser.add_argument("--out", default=os.path.join("docs", "bench_directional.md"))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rows = []
    for n in args.sizes:
        env = DirectionalTerrain(num_envs=n, seed=0)
        metered = TransformedEnv(
            DirectionalTerrain(num_envs=n, seed=0), Compose(FinslerTransform(), EnergyMeter())
        )
        row = {
            "N": n,
            "rollout": rollout_rate(env, args.steps, args.repeats),
            "step_and_maybe_reset": loop_rate(env, args.steps, args.repeats),
            "+ FinslerTransform + EnergyMeter": loop_rate(metered, args.steps, args.repeats),
        }
        rows.append(row)
        print(
            f"N={n:6d}  rollout {row['rollout'] / 1e6:6.2f} M steps/s  "
            f"step_and_maybe_reset {row['step_and_maybe_reset'] / 1e6:6.2f} M steps/s  "
            f"+Finsler+EnergyMeter {row['+ FinslerTransform + EnergyMeter'] / 1e6:6.2f} M steps/s"
        )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [
        "# DirectionalTerrain throughput (the class, on the DirectionalTerrain-contour layout)",
        "",
        "Env steps per second (batch size x batched steps / wall time), random actions "
        "(`env.rand_action`), inside TorchRL, auto-reset on. Best of "
        f"{args.repeats} runs of {args.steps} batched steps after a warm-up, "
        f"`torch.set_num_threads({args.threads})`, CPU, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"1-min load average {load:.1f} at the end of the run (the machine was shared), "
        f"torch {torch.__version__}. Produced by `python benchmarks/directional_throughput.py`.",
        "",
        "| N | `env.rollout` (M steps/s) | `step_and_maybe_reset` loop (M steps/s) "
        "| loop + FinslerTransform + EnergyMeter (M steps/s) |",
        "| ---: | ---: | ---: | ---: |",
    ]
    for row in rows:
        lines.append(
            f"| {row['N']} | {row['rollout'] / 1e6:.2f} | {row['step_and_maybe_reset'] / 1e6:.2f} "
            f"| {row['+ FinslerTransform + EnergyMeter'] / 1e6:.2f} |"
        )
    lines += [
        "",
        "Target (issue 4): >= 1,000,000 env steps/s at N=4096 on this CPU. `env.rollout` also "
        "stacks the whole trajectory into one TensorDict, which the loop (what collectors "
        "run) does not.",
        "",
    ]
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
