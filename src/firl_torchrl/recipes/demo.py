"""The main job: ``firl compare`` on DirectionalTerrain, ppo / ppo_finsler / dist_ppo / firl x 3 seeds.

``python -m firl_torchrl.recipes.demo [out=<folder>] [extra overrides]`` (what ``make demo``
runs) is the same as::

    firl compare task=DirectionalTerrain methods=[ppo,ppo_finsler,dist_ppo,firl] \\
        seeds=[0,1,2] episodes=100 jobs=2 out=results/demo <PRESET overrides>

:data:`PRESET` sizes each run so that the twelve runs (two at a time, one per core) fit in
well under five minutes on two CPU cores: 4096 frames per batch from 128 parallel envs in
one process, 4 epochs of 512-frame minibatches (fewer, larger updates than the MuJoCo
recipe), 30 iterations (122,880 frames per run), learning rate 1e-3 (the recipe's 3e-4 is
sized for 1M frames; at this budget it leaves PPO short of the goal on some seeds), and
K = 16 quantiles for the risk methods (the quantile-Huber loss costs O(K^2) per sample;
K = 32 made the quantile methods twice as slow as PPO). Every method gets the same preset.
Run from the repository, the figures are also copied to ``docs/img/demo_*.png``.
"""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

from firl_torchrl.cli import main as cli_main

#: the per-run budget of the demo (hydra overrides on top of the recipes, for every method)
PRESET = (
    "collector.frames_per_batch=4096",
    "task.num_envs=128",
    "ppo.epochs=4",
    "ppo.mini_batch_size=512",
    "collector.total_frames=122880",
    "optim.lr=1e-3",
    "method.num_quantiles=16",
    "checkpoint.every=10",
)
METHODS = "[ppo,ppo_finsler,dist_ppo,firl]"
#: figures copied to ``docs/img/demo_<name>`` when run from the repository
FIGURES = ("pareto.png", "learning_curves.png", "trajectories.png")


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not any(a.startswith("out=") for a in args):
        args.append("out=results/demo")
    out = Path(next(a for a in args if a.startswith("out=")).split("=", 1)[1])
    t0 = time.perf_counter()
    rc = cli_main(
        [
            "compare",
            "task=DirectionalTerrain",
            f"methods={METHODS}",
            "seeds=[0,1,2]",
            "episodes=100",
            "jobs=2",
            *PRESET,
            *args,
        ]
    )
    img = Path("docs/img")
    if rc == 0 and img.is_dir() and (Path("src") / "firl_torchrl").is_dir():
        for name in FIGURES:
            if (out / name).is_file():
                shutil.copyfile(out / name, img / f"demo_{name}")
    print(f"demo wall time: {time.perf_counter() - t0:.0f} s")
    return rc


if __name__ == "__main__":
    sys.exit(main())
