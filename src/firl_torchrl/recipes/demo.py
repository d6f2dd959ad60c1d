"""The main job: ``firl compare`` on DirectionalTerrain, ppo / ppo_finsler / dist_ppo / firl x 3 seeds.

``python -m firl_torchrl.recipes.demo [out=<folder>] [extra overrides]`` (what ``make demo``
runs) is the same as::

    firl compare task=DirectionalTerrain methods=[ppo,ppo_finsler,dist_ppo,firl] \\
        seeds=[0,1,2] episodes=100 jobs=2 out=results/demo <PRESET overrides>

:data:`PRESET` sizes each run so that the twelve runs fit in about five minutes on two CPU
cores: 4096 frames per batch from 128 parallel envs in one process, 4 epochs of 512-frame
minibatches (fewer, larger updates than the MuJoCo recipe), 40 iterations (163,840 frames).
"""

from __future__ import annotations

import sys
import time

from firl_torchrl.cli import main as cli_main

#: the per-run budget of the demo (hydra overrides on top of the recipes)
PRESET = (
    "collector.frames_per_batch=4096",
    "task.num_envs=128",
    "ppo.epochs=4",
    "ppo.mini_batch_size=512",
    "collector.total_frames=163840",
    "checkpoint.every=10",
)
METHODS = "[ppo,ppo_finsler,dist_ppo,firl]"


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not any(a.startswith("out=") for a in args):
        args.append("out=results/demo")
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
    print(f"demo wall time: {time.perf_counter() - t0:.0f} s")
    return rc


if __name__ == "__main__":
    sys.exit(main())
