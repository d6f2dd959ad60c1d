"""The main job: ``firl compare`` on DirectionalTerrain, ppo / ppo_finsler / cvar_ppo / dist_ppo / firl x 5 seeds.

``firl demo [out=<folder>] [extra overrides]`` (what ``make demo`` runs) is the same as::

    firl compare task=DirectionalTerrain methods=[ppo,ppo_finsler,cvar_ppo,dist_ppo,firl] \\
        seeds=[0,1,2,3,4] episodes=1000 jobs=2 out=results/demo <PRESET overrides>

:data:`PRESET` sizes each run so that the twenty-five runs (two at a time, one per core), each
evaluated on :data:`EPISODES` episodes, fit in five minutes on two CPU cores: 4096 frames per batch from 128 parallel envs in
one process, 4 epochs of 512-frame minibatches (fewer, larger updates than the MuJoCo
recipe), 30 iterations (122,880 frames per run), learning rate 1e-3 (the recipe's 3e-4 is
sized for 1M frames; at this budget it leaves PPO short of the goal on some seeds), and
K = 16 quantiles for the risk methods (the quantile-Huber loss costs O(K^2) per sample;
K = 32 made the quantile methods twice as slow as PPO). Every method gets the same preset.
Five seeds, because learning can fail: the table counts the seeds that reach the goal.

The demo writes only under ``out`` (``results/demo``): it never touches a tracked file.
``firl demo publish [out=results/demo]`` (``make docs-results``,
for maintainers, after a demo) copies the demo's table into README.md and the docs pages
between the markers ``<!-- demo-table:start -->`` and ``<!-- demo-table:end -->`` and its
figures to ``docs/img/demo_*.png`` (:func:`publish`). This module holds the demo's recipe
(:data:`PRESET`, :data:`METHODS`, :data:`SEEDS`, :data:`EPISODES`; :func:`compare_args`) and
:func:`publish`; the command itself is ``firl demo`` (:mod:`firl_torchrl.cli`).
"""

from __future__ import annotations

import re
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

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
#: the methods the demo compares (in table order)
METHODS = ("ppo", "ppo_finsler", "cvar_ppo", "dist_ppo", "firl")
#: evaluation episodes per run (the table's binomial and bootstrap intervals pool the seeds')
EPISODES = 1000
#: the training seeds of every method
SEEDS = (0, 1, 2, 3, 4)
#: the demo's output folder (the only place it writes)
OUT = "results/demo"
#: figures :func:`publish` copies to ``docs/img/demo_<name>``
FIGURES = ("pareto.png", "learning_curves.png", "trajectories.png")
#: the markers around the demo table in README.md / docs/*.md
TABLE_START, TABLE_END = "<!-- demo-table:start -->", "<!-- demo-table:end -->"
_TABLE = re.compile(re.escape(TABLE_START) + r"\n.*?" + re.escape(TABLE_END), re.DOTALL)


def publish(out: str | Path = OUT, root: str | Path = ".") -> list[Path]:
    """Copy a finished demo's table and figures into the repository's README.md and docs/.

    The table (``<out>/comparison.md``) replaces what lies between :data:`TABLE_START` and
    :data:`TABLE_END` in ``README.md`` and every ``docs/*.md`` that has the markers; the
    figures :data:`FIGURES` go to ``docs/img/demo_<name>``.

    Returns:
        The files written.

    Raises:
        FileNotFoundError: ``out`` lacks the table or a figure (run ``make demo`` first), or
            no page under ``root`` carries the markers.
    """
    out, root = Path(out), Path(root)
    table = out / "comparison.md"
    missing = [p for p in [table, *(out / f for f in FIGURES)] if not p.is_file()]
    if missing:
        raise FileNotFoundError(
            f"publish: {', '.join(map(str, missing))} missing; run `make demo` first."
        )
    block = f"{TABLE_START}\n{table.read_text(encoding='utf-8').strip()}\n{TABLE_END}"
    written = []
    for page in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        if not page.is_file():
            continue
        text = page.read_text(encoding="utf-8")
        new, n = _TABLE.subn(lambda _: block, text)
        if n and new != text:
            page.write_text(new, encoding="utf-8")
            written.append(page)
        elif n:
            written.append(page)
    if not written:
        raise FileNotFoundError(f"publish: no page under {root} has the {TABLE_START} markers.")
    img = root / "docs" / "img"
    img.mkdir(parents=True, exist_ok=True)
    for name in FIGURES:
        written.append(Path(shutil.copyfile(out / name, img / f"demo_{name}")))
    return written


def compare_args(args: Sequence[str] = ()) -> list[str]:
    """The ``firl compare`` arguments of the demo, ``args`` last (they win), and
    ``out=`` :data:`OUT` unless ``args`` name one.

    Examples:
        >>> compare_args(["seeds=[0]"])[:3], compare_args()[-1]
        (['task=DirectionalTerrain', 'methods=[ppo,ppo_finsler,cvar_ppo,dist_ppo,firl]', 'seeds=[0,1,2,3,4]'], 'out=results/demo')
    """
    args = list(args)
    if not any(a.startswith("out=") for a in args):
        args.append(f"out={OUT}")
    return [
        "task=DirectionalTerrain",
        f"methods=[{','.join(METHODS)}]",
        f"seeds=[{','.join(map(str, SEEDS))}]",
        f"episodes={EPISODES}",
        "jobs=2",
        *PRESET,
        *args,
    ]


if __name__ == "__main__":
    print(
        "python -m firl_torchrl.recipes.demo is now `firl demo` (what `make demo` runs; "
        "`firl demo publish` for `make docs-results`).",
        file=sys.stderr,
    )
    sys.exit(2)
