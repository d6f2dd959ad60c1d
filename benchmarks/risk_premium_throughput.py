"""Training frames/s of FiRL (the risk-premium learner) against ppo_finsler and firl_nested.

``python benchmarks/risk_premium_throughput.py [iterations] [rounds] [--fast] [--task T] [arm ...]`` on
DirectionalTerrain at the demo PRESET's batch shape (4096 frames from 128 robots, 4 epochs of 512;
``--task T``: another task at its recipe's defaults, e.g. ``SlopedHopper-12`` on its default
collection path, ``collector.sync=auto``, which overlaps from 20 iterations on):
``method=ppo_finsler``, ``method=firl`` (the recipe default: ``FiRLLoss``,
``RiskPremiumGAE``, the premium critic) and ``method=firl_nested`` (the one-step nested
learner). Each round runs each arm for ``iterations`` iterations, alternating the order; the
fps of an arm is the median over its iterations after the first. Timings are only comparable
as ratios within one run; run it through ``cpu-guard`` and write the load beside them.
``--fast``: every arm on the fast path's update (``compile=true optim.fused=true``; the
collection stays collect-then-update), whose compile time falls in the first iteration.
An arm is ``method[:override[:override...]]`` (e.g. ``firl:method.loss.head_epochs=1``); the
default arms are the three above, and ``ppo_finsler`` always runs first, as the baseline.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile

from omegaconf import DictConfig

from firl_torchrl.recipes.config import compose
from firl_torchrl.recipes.demo import PRESET
from firl_torchrl.recipes.train import train


def arm_config(
    arm: str,
    total_frames: int,
    *extra: str,
    run_dir: str | None = None,
    task: str = "DirectionalTerrain",
) -> DictConfig:
    """The recipe of ``arm`` (``method[:override[:override...]]``) on ``task``,
    ``total_frames`` frames, no progress bar; ``extra`` overrides go first (the arm's own win).
    On DirectionalTerrain the demo PRESET's batch shape, on any other task its recipe's
    defaults (a MuJoCo task: 2,048 frames per batch, 10 epochs of 64). One place for the arm
    syntax of the throughput benchmarks."""
    name, *overrides = arm.split(":")
    preset = PRESET if task == "DirectionalTerrain" else ()
    return compose(
        [
            *extra,
            *overrides,
            f"method={name}",
            f"task={task}",
            *[p for p in preset if not p.startswith("collector.total_frames")],
            f"collector.total_frames={total_frames}",
            "progress=false",
            *([f"run_dir={run_dir}"] if run_dir else []),
        ]
    )


def _cfg(
    arm: str,
    iterations: int,
    run_dir: str,
    extra: tuple[str, ...] = (),
    task: str = "DirectionalTerrain",
) -> DictConfig:
    run = f"{run_dir}/{arm.replace(':', '_').replace('=', '-')}"
    fpb = int(arm_config(arm, 1, *extra, task=task).collector.frames_per_batch)
    return arm_config(arm, fpb * iterations, *extra, run_dir=run, task=task)


DEFAULT_ARMS = ("firl", "firl_nested")


def main(
    iterations: int = 3,
    rounds: int = 2,
    fast: bool = False,
    arms: tuple[str, ...] = DEFAULT_ARMS,
    task: str = "DirectionalTerrain",
) -> None:
    extra = ("compile=true", "optim.fused=true") if fast else ()
    arms = ("ppo_finsler", *(a for a in arms if a != "ppo_finsler"))
    fps = {a: [] for a in arms}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            for name in arms if r % 2 == 0 else arms[::-1]:
                hist = train(_cfg(name, iterations, f"{tmp}/{r}", extra, task)).history
                fps[name].append(statistics.median(h["fps"] for h in hist[1:]))
                print(r, name, round(fps[name][-1], 1), flush=True)
    ratio = {a: [x / y for x, y in zip(fps[a], fps["ppo_finsler"])] for a in arms[1:]}
    print(
        "RESULT "
        + json.dumps(
            {
                "task": task,
                "path": "fast (compile, fused Adam)" if fast else "the task's default",
                "fps_median": {a: statistics.median(v) for a, v in fps.items()},
                "ratio_to_ppo_finsler_per_round": ratio,
            }
        )
    )


if __name__ == "__main__":
    argv = sys.argv[1:]
    task = "DirectionalTerrain"
    if "--task" in argv:
        i = argv.index("--task")
        task = argv[i + 1]
        del argv[i : i + 2]
    args = [a for a in argv if a != "--fast"]
    numbers = [int(a) for a in args if a.isdigit()][:2]
    arms = tuple(a for a in args if not a.isdigit())
    main(*numbers, fast="--fast" in argv, arms=arms or DEFAULT_ARMS, task=task)
