r"""The MuJoCo reproduction of the FiRL page's table: a resumable grid of task x method x seed.

Usage::

    python benchmarks/reproduce.py --grid hopper [--frames N] [--seeds 0,1,2] [--jobs J]
                                   [--ray ADDRESS] [--episodes E]
    python benchmarks/reproduce.py --grid hopper --list     # every run and its state
    python benchmarks/reproduce.py --robustness             # the hopper runs on other slopes, tilts
    python benchmarks/reproduce.py --report                 # docs/results.md from the CSVs

Grids (:data:`GRIDS`; ``--frames`` defaults to the page's 1M, the Spot ramp to 100k):

* ``hopper``: SlopedHopper-12 x the page's seven methods (ppo, ppo_finsler, cvar_ppo,
  dist_ppo, riemannian_ppo, quasimetric_ppo, firl) x seeds;
* ``walker_cheetah``: SlopedWalker2d-5, SlopedHalfCheetah-5 x (ppo, ppo_finsler, firl);
* ``slope``: SlopedHopper at 0, 3, 6, 9, 12 deg (``+task.env_kwargs.slope_deg``) x (ppo, firl);
* ``noise``: SlopedHopper-12 with perception noise on the terrain normal, sigma 0, 2, 5 deg
  (``+task.env_kwargs.normal_noise_deg``: :class:`~firl_torchrl.transforms.MujocoKinematics`
  tilts the *reported* normal; the physics and the policy's observation do not see it, only
  the Finsler cost does) x (ppo, firl);
* ``spot``: SpotRamp x (ppo, firl) x seed 0;
* ``walker_entropy``: a diagnostic beside the table: SlopedWalker2d-5 x firl with
  ``method.loss.entropy_coeff=0.0`` (label ``SlopedWalker2d-5-entropy0``; the recipe's 0.03 was
  set on DirectionalTerrain, and ppo and ppo_finsler train with 0) x seeds;
* ``smoke``: DirectionalTerrain x (ppo, firl) x seed 0 at 8,192 frames: the machinery in a
  minute or two (give it ``--out`` elsewhere: it is not part of the page's table).

Each run is the recipe ``method=<m> task=<t> seed=<k> collector.total_frames=<N>`` trained by
:func:`firl_torchrl.recipes.train` into ``benchmarks/results/<task>/<method>/seed<k>/`` and
evaluated like ``firl compare`` (:func:`firl_torchrl.recipes.compare._evaluate`: ``--episodes``
episodes, evaluation seed ``10_000 + k``, the task's Finsler weights and fall penalty for every
method), with both the deterministic and the stochastic policy on the same seeds; the tables
compare the deterministic one with the page (:data:`STOCHASTIC`). A run folder holds

* ``metrics.csv`` (one row: the evaluation metrics, the frames trained, the wall time),
  written last: a run with it is finished and skipped by a rerun;
* ``episodes.csv`` (per episode of the deterministic policy: success, fall, cost, energy,
  distance, impact, ...: what the table's Wilson and bootstrap intervals pool),
  ``episodes_stochastic.csv`` (the same for the stochastic policy) and ``history.csv`` (the
  training curve);
* ``checkpoint.pt`` (git-ignored): a killed run resumes from it (``resume=<folder>``). The
  resumed run is composed from the same overrides, not from paths stored in the checkpoint,
  so a results folder copied to another machine or a fresh clone resumes there too.

Runs go to a local process pool (``--jobs``, spawn; ``--jobs 1``: in this process) or, with
``--ray ADDRESS`` (``auto``, ``ray://host:10001``, or ``local`` for a one-machine cluster), one
Ray task per run (``num_cpus=1``); the run's CSVs come back to the driver and are written
under its results folder (the checkpoint stays on the node that ran it).

``--report`` reads every finished run and writes ``docs/results.md`` (per task: the
``firl compare`` table with intervals, the page's numbers beside ours, the learning curves,
Pareto and robustness figures, and the page's claims marked "reproduced", "not reproduced" or
"not measured" by the rule written in the page).
"""

from __future__ import annotations

import argparse
import copy
import csv
import io
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
REPORT = ROOT / "docs" / "results.md"
IMG = ROOT / "docs" / "img"

#: the FiRL page's seven MuJoCo methods, in its table order
SEVEN = (
    "ppo",
    "cvar_ppo",
    "dist_ppo",
    "riemannian_ppo",
    "quasimetric_ppo",
    "ppo_finsler",
    "firl",
)
#: the page's name of each method
PAGE_NAMES = {
    "ppo": "PPO",
    "cvar_ppo": "CVaR-PPO",
    "dist_ppo": "Distributional RL",
    "riemannian_ppo": "Riemannian PPO",
    "quasimetric_ppo": "Quasi-metric",
    "ppo_finsler": "PPO+Finsler",
    "firl": "FiRL",
}
#: the page's MuJoCo aggregate (SlopedHopper-12, Walker2d-5, HalfCheetah-5): success %,
#: energy (normalised to PPO), CVaR_0.1 (the page's units)
PAGE_MUJOCO = {
    "ppo": (88.5, 1.00, 1.50),
    "cvar_ppo": (92.3, 1.15, 1.20),
    "dist_ppo": (90.1, 1.05, 1.35),
    "riemannian_ppo": (91.0, 0.98, 1.40),
    "quasimetric_ppo": (89.7, 1.10, 1.32),
    "ppo_finsler": (94.6, 0.93, 1.25),
    "firl": (97.4, 0.87, 0.80),
}
#: the success claim, with the page's MuJoCo aggregate success of PPO and FiRL (docs/reference.md)
SUCCESS_CLAIM = (
    f"SlopedHopper-12: PPO at about {PAGE_MUJOCO['ppo'][0]}% success, FiRL at about "
    f"{PAGE_MUJOCO['firl'][0]}% (the page's MuJoCo aggregate, docs/reference.md)"
)
#: the tasks the page gives numbers for (the MuJoCo aggregate's three, the Spot ramp)
PAGE_TASKS = ("SlopedHopper-12", "SlopedWalker2d-5", "SlopedHalfCheetah-5", "SpotRamp")
#: the page's Spot ramp (Isaac Sim): success %, energy per m (normalised), CVaR, fall %
PAGE_SPOT_RAMP = {"ppo": (88, 1.00, 1.40, 12), "firl": (96, 0.95, 0.78, 5)}
#: the page's success % of FiRL under noise on the terrain normal (sigma deg -> %)
PAGE_NOISE = {0.0: 98.0, 2.0: 96.5, 5.0: 94.2}
#: evaluation seed of training seed k: EVAL_SEED_OFFSET + k (firl compare's)
FINISHED = "metrics.csv"
#: per-episode columns written to episodes.csv
EPISODE_COLUMNS = (
    "success",
    "fall",
    "cost",
    "energy",
    "distance",
    "peak_contact_force",
    "finsler_cost",
    "length",
    "return",
)
#: the prefix of the stochastic policy's metrics in metrics.csv (``stochastic_success_rate``, ...)
#: Every run is evaluated with both policies on the same seeds: the deterministic one (the mean
#: action) is the one the tables compare with the page's numbers (decided 2026-12-23 from the
#: ppo pilot alone, before any FiRL grid number existed: docs/notes/2026-12-23_mujoco-pilot.md);
#: the stochastic one (sampled actions, as in training) is reported beside it.
STOCHASTIC = "stochastic_"
#: evaluation metrics written to metrics.csv (means over the run's episodes; CVaR over them)
METRIC_COLUMNS = (
    "success_rate",
    "fall_rate",
    "energy",
    "energy_per_metre",
    "cvar_cost",
    "cvar_impact",
    "distance",
    "return",
)


@dataclass(frozen=True)
class Run:
    """One (task, method, seed) of a grid.

    ``label``: the results folder's task name (``SlopedHopper-12``, ``SlopedHopper-slope3``);
    ``task``: the recipe (``task=<task>``); ``overrides``: the label's extra hydra overrides
    (the slope, the noise); ``sweep``: ``{"slope_deg": 3.0}`` or ``{"normal_noise_deg": 2.0}``.
    """

    label: str
    task: str
    method: str
    seed: int
    overrides: tuple[str, ...] = ()
    sweep: tuple[tuple[str, float], ...] = ()

    def folder(self, root: Path) -> Path:
        return Path(root) / self.label / self.method / f"seed{self.seed}"

    @property
    def name(self) -> str:
        return f"{self.label}/{self.method}/seed{self.seed}"


@dataclass(frozen=True)
class Grid:
    """A grid: ``(label, task, overrides, sweep)`` cells x methods x seeds (``methods`` in
    run order)."""

    cells: tuple[tuple[str, str, tuple[str, ...], tuple[tuple[str, float], ...]], ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...] = (0, 1, 2)
    frames: int = 1_000_000

    def runs(self, seeds: Sequence[int] | None = None) -> list[Run]:
        """Seed-major order: every method's seed 0 before any seed 1 (a grid stopped early
        has whole seeds of every method, not all seeds of the first methods)."""
        out = []
        for s in self.seeds if seeds is None else seeds:
            for label, task, ov, sweep in self.cells:
                for m in self.methods:
                    out.append(Run(label, task, m, int(s), tuple(ov), tuple(sweep)))
        return out


#: the hopper grid's run order: the methods the page's claims compare first (PPO, FiRL,
#: CVaR-PPO), so that a grid stopped early has the claims' runs (the tables keep SEVEN's order)
HOPPER_ORDER = (
    "ppo",
    "firl",
    "cvar_ppo",
    "ppo_finsler",
    "dist_ppo",
    "riemannian_ppo",
    "quasimetric_ppo",
)


def _cell(task: str) -> tuple:
    return (task, task, (), ())


#: the stress test's tasks (``-wind``: gusts of std 0.125 m g sin(slope) along the slope)
STRESS_TASKS = ("SlopedHopper-12-wind", "SlopedWalker2d-5-wind", "SlopedHalfCheetah-5-wind")

#: the ``walker_entropy`` grid's label (a diagnostic: its own section, not a task table)
ENTROPY_LABEL = "SlopedWalker2d-5-entropy0"

GRIDS: dict[str, Grid] = {
    "hopper": Grid((_cell("SlopedHopper-12"),), HOPPER_ORDER),
    "walker_cheetah": Grid(
        (_cell("SlopedWalker2d-5"), _cell("SlopedHalfCheetah-5")), ("ppo", "ppo_finsler", "firl")
    ),
    "slope": Grid(
        tuple(
            (
                f"SlopedHopper-slope{a}",
                "SlopedHopper-12",
                (f"+task.env_kwargs.slope_deg={float(a)}",),
                (("slope_deg", float(a)),),
            )
            for a in (0, 3, 6, 9, 12)
        ),
        ("ppo", "firl"),
    ),
    "noise": Grid(
        tuple(
            (
                f"SlopedHopper-12-noise{s}",
                "SlopedHopper-12",
                (f"+task.env_kwargs.normal_noise_deg={float(s)}",),
                (("normal_noise_deg", float(s)),),
            )
            for s in (0, 2, 5)
        ),
        ("ppo", "firl"),
    ),
    "spot": Grid((_cell("SpotRamp"),), ("ppo", "firl"), seeds=(0,), frames=100_000),
    # a diagnostic, not the page's table: firl on SlopedWalker2d-5 without its entropy bonus
    # (method.loss.entropy_coeff 0.03, set on DirectionalTerrain; ppo and ppo_finsler use 0)
    "walker_entropy": Grid(
        (
            (
                ENTROPY_LABEL,
                "SlopedWalker2d-5",
                ("method.loss.entropy_coeff=0.0",),
                (("entropy_coeff", 0.0),),
            ),
        ),
        ("firl",),
    ),
    # the stress test (issue 42; docs/notes/2026-12-25_stress-test.md): the three tasks with
    # along-slope gusts, the observation normalised (task.obs_norm); the risk-neutral baselines
    # first (`--methods ppo,cvar_ppo` runs them alone while the shaping recipes settle)
    "stress": Grid(
        tuple(_cell(t) for t in STRESS_TASKS),
        ("ppo", "cvar_ppo", "ppo_finsler", "firl"),
    ),
    # the machinery on the seeds' terrain in a minute or two (not part of the page's table)
    "smoke": Grid((_cell("DirectionalTerrain"),), ("ppo", "firl"), seeds=(0,), frames=8192),
}


# ------------------------------------------------------------------------- one run
def _csv_text(rows: Sequence[dict[str, Any]]) -> str:
    columns = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(r)
    return buf.getvalue()


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(tmp, path)


def run_overrides(run: Run, folder: Path, frames: int, extra: Sequence[str] = ()) -> list[str]:
    """The hydra overrides of ``run`` (``resume=<folder>`` when it holds a checkpoint)."""
    from firl_torchrl.recipes.checkpoint import CHECKPOINT

    ov = [
        f"method={run.method}",
        f"task={run.task}",
        f"seed={run.seed}",
        f"run_dir={folder}",
        "progress=false",
        f"collector.total_frames={int(frames)}",
        *run.overrides,
        *extra,
    ]
    if (folder / CHECKPOINT).is_file():
        ov.append(f"resume={folder}")
    return ov


def run_one(
    run: Run, root: str, frames: int, episodes: int, extra: Sequence[str] = ()
) -> dict[str, Any]:
    """Train (or resume) and evaluate one run; write its CSVs; return them as text.

    Returns ``{"name", "status": "skipped"|"done", "files": {file name: text}, "row"}``.
    """
    import torch

    from firl_torchrl.recipes import compose, train
    from firl_torchrl.recipes.compare import EVAL_SEED_OFFSET, _evaluate

    folder = run.folder(Path(root))
    if (folder / FINISHED).is_file():
        return {"name": run.name, "status": "skipped", "files": {}, "row": None}
    overrides = run_overrides(run, folder, frames, extra)
    resumed = any(o.startswith("resume=") for o in overrides)
    t0 = time.perf_counter()
    cfg = compose(overrides)
    result = train(cfg)
    t_train = time.perf_counter() - t0
    evaluation = _evaluate(
        result.policy, cfg, episodes, [EVAL_SEED_OFFSET + run.seed], deterministic="both"
    )
    sub, stoch = evaluation["deterministic"], evaluation["stochastic"]
    eps = sub["episodes"][0]

    def episode_rows(eps) -> list[dict[str, Any]]:
        return [
            {
                k: (int(eps[k][i]) if eps[k].dtype == torch.bool else float(eps[k][i]))
                for k in EPISODE_COLUMNS
                if k in eps.keys()
            }
            for i in range(eps.batch_size[0])
        ]

    ep_rows = episode_rows(eps)
    hist_keys = [k for k in dict.fromkeys(k for h in result.history for k in h)]
    hist_rows = [{k: h.get(k, "") for k in hist_keys} for h in result.history]
    row: dict[str, Any] = {
        "task": run.label,
        "task_id": str(cfg.task.id),
        "method": run.method,
        "seed": run.seed,
        "eval_seed": EVAL_SEED_OFFSET + run.seed,
        **{k: v for k, v in run.sweep},
        "frames": int(result.frames),
        "iterations": int(result.iterations),
        # the recipe's observation normalisation (task.obs_norm; the calm grids trained without)
        "obs_norm": int(bool(cfg.task.get("obs_norm", False))),
        # the shaping coefficient's rule (task.cost_rule), for the methods that shape
        "cost_rule": str(cfg.task.get("cost_rule", "fixed")) if cfg.method.finsler else "",
        "episodes": int(eps.batch_size[0]),
        **{k: float(sub[k][0]) for k in METRIC_COLUMNS if k in sub.keys()},
        **{f"{STOCHASTIC}{k}": float(stoch[k][0]) for k in METRIC_COLUMNS if k in stoch.keys()},
        "resumed": int(resumed),
        "wall_s_this_session": round(time.perf_counter() - t0, 1),
        "train_s_this_session": round(t_train, 1),
        "overrides": " ".join(o for o in overrides if not o.startswith(("run_dir=", "resume="))),
    }
    files = {
        "episodes.csv": _csv_text(ep_rows),
        "episodes_stochastic.csv": _csv_text(episode_rows(stoch["episodes"][0])),
        "history.csv": _csv_text(hist_rows),
        FINISHED: _csv_text([row]),  # last: its presence marks the run finished
    }
    for name, text in files.items():
        _write_atomic(folder / name, text)
    return {"name": run.name, "status": "done", "files": files, "row": row}


def _line(res: dict[str, Any], done: int, total: int, t0: float) -> str:
    head = f"[{done}/{total}, {time.perf_counter() - t0:.0f} s] {res['name']}"
    if res["status"] == "skipped":
        return f"{head}: finished before, skipped"
    r = res["row"]
    return (
        f"{head}: {r['frames']} frames, success {r['success_rate']:.3f}, fall "
        f"{r['fall_rate']:.3f}, CVaR_0.1 cost {r['cvar_cost']:.3f}, "
        f"{r['wall_s_this_session']:.0f} s{' (resumed)' if r['resumed'] else ''}"
    )


def run_grid(
    runs: Sequence[Run],
    root: Path,
    frames: int,
    episodes: int,
    jobs: int = 1,
    ray_address: str | None = None,
    extra: Sequence[str] = (),
    log=print,
) -> list[dict[str, Any]]:
    """Run every unfinished run of ``runs`` (finished ones are skipped); see the module doc.

    Every recipe is composed (so validated) before the first run starts.
    """
    from firl_torchrl.recipes import compose
    from firl_torchrl.recipes.train import check_config

    root = Path(root)
    for r in {(r.task, r.method, r.overrides): r for r in runs}.values():
        check_config(compose(run_overrides(r, root / "_probe", frames, extra)))
    short = [
        (r.name, f)
        for r in runs
        if (r.folder(root) / FINISHED).is_file()
        and (f := int(float(_read_csv(r.folder(root) / FINISHED)[0]["frames"]))) < frames
    ]
    if short:
        name, f = short[0]
        raise ValueError(
            f"{name} finished at {f:,} frames, but frames={frames:,}: {len(short)} finished "
            f"run(s) of a smaller budget would be skipped as if they were this grid's. Move "
            f"them out of {root} (or pass --frames {f})."
        )
    todo = [r for r in runs if not (r.folder(root) / FINISHED).is_file()]
    skipped = len(runs) - len(todo)
    if skipped:
        log(f"{skipped} of {len(runs)} runs finished before: skipped")
    t0, out = time.perf_counter(), []
    args = [(r, str(root), int(frames), int(episodes), list(extra)) for r in todo]
    if ray_address:
        import ray

        if not ray.is_initialized():
            if ray_address == "local":
                ray.init(include_dashboard=False)
            else:
                ray.init(address=ray_address)
        module = sys.modules[run_one.__module__]
        if module.__name__ != "__main__":  # (imported as a module: the workers may lack it)
            from ray import cloudpickle

            cloudpickle.register_pickle_by_value(module)
        remote = ray.remote(num_cpus=1)(run_one)
        pending = {remote.remote(*a): a[0] for a in args}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            pending.pop(ready[0])
            res = ray.get(ready[0])
            folder = next(r for r in todo if r.name == res["name"]).folder(root)
            for name, text in res["files"].items():
                if name != FINISHED:
                    _write_atomic(folder / name, text)
            if FINISHED in res["files"]:  # last, as in run_one
                _write_atomic(folder / FINISHED, res["files"][FINISHED])
            out.append(res)
            log(_line(res, len(out), len(args), t0))
    elif jobs > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
            futures = [pool.submit(run_one, *a) for a in args]
            for fut in as_completed(futures):
                out.append(fut.result())
                log(_line(out[-1], len(out), len(args), t0))
    else:
        for a in args:
            out.append(run_one(*a))
            log(_line(out[-1], len(out), len(args), t0))
    return out


def run_state(run: Run, root: Path) -> str:
    """``finished``, ``partial (<frames> frames ...)`` (a checkpoint to resume) or ``not started
    (no checkpoint yet)`` (a run in its first checkpoint interval reads so too)."""
    folder = run.folder(root)
    if (folder / FINISHED).is_file():
        return "finished"
    ckpt = folder / "checkpoint.pt"
    if ckpt.is_file():
        import torch

        try:
            frames = torch.load(ckpt, map_location="cpu", weights_only=False)["frames"]
            return f"partial ({int(frames):,} frames in its checkpoint)"
        except Exception:
            return "partial (unreadable checkpoint)"
    return "not started (no checkpoint yet)"


# ------------------------------------------------------------------------- robustness
#: evaluation-only robustness of the policies trained on SlopedHopper-12 (no training): the
#: slopes they are evaluated on (noise 0) and the noise levels on the terrain normal (at the
#: training slope). The noise (``normal_noise_deg``, :class:`~firl_torchrl.transforms.MujocoKinematics`)
#: tilts the normal that the Finsler cost reads; the physics and the policy's observation do
#: not see it, so only the cost columns can move with it (success and fall cannot).
ROBUST_TASK = "SlopedHopper-12"
#: the slope ROBUST_TASK trains on (its id's; its recipe sets no ``slope_deg``)
ROBUST_TRAIN_SLOPE = 12.0
ROBUST_SLOPES = (0.0, 3.0, 6.0, 9.0, 12.0)
ROBUST_NOISE = (2.0, 5.0)
#: the per-run file of the robustness pass (one row per slope x noise x policy)
ROBUST_FILE = "robustness.csv"
#: physical noise on the terrain normal: the floor's slope drawn from N(training slope, sigma^2)
#: per block of episodes (sigma in deg), which the physics and so the policy do see
ROBUST_TILT = (2.0, 5.0)
#: blocks of the tilt pass: ``episodes // TILT_BLOCKS`` episodes on each drawn slope
TILT_BLOCKS = 10
#: the per-run file of the tilt pass (one row per sigma x policy)
TILT_FILE = "robustness_tilt.csv"


def robustness_one(folder: Path, episodes: int, seed: int) -> list[dict[str, Any]]:
    """Evaluate the checkpoint in ``folder`` at every :data:`ROBUST_SLOPES` (noise 0) and every
    :data:`ROBUST_NOISE` (the training slope), both policies, ``episodes`` episodes on the
    run's evaluation seed; write ``folder/robustness.csv`` and return its rows."""
    from omegaconf import OmegaConf

    from firl_torchrl.recipes.compare import EVAL_SEED_OFFSET, _evaluate, load_actor

    actor, cfg = load_actor(folder)
    train_slope = float(cfg.task.env_kwargs.get("slope_deg", ROBUST_TRAIN_SLOPE))
    points = [(a, 0.0) for a in ROBUST_SLOPES] + [(train_slope, n) for n in ROBUST_NOISE]
    rows = []
    for slope, noise in points:
        c = copy.deepcopy(cfg)
        OmegaConf.set_struct(c, False)
        c.task.env_kwargs.slope_deg = float(slope)
        if noise or "normal_noise_deg" in c.task.env_kwargs:
            c.task.env_kwargs.normal_noise_deg = float(noise)
        ev = _evaluate(actor, c, episodes, [EVAL_SEED_OFFSET + seed], deterministic="both")
        for policy in ("deterministic", "stochastic"):
            sub = ev[policy]
            rows.append(
                {
                    "method": str(cfg.method.name) if "name" in cfg.method else folder.parent.name,
                    "seed": seed,
                    "slope_deg": float(slope),
                    "normal_noise_deg": float(noise),
                    "policy": policy,
                    "episodes": int(sub["episodes"][0].batch_size[0]),
                    **{k: float(sub[k][0]) for k in METRIC_COLUMNS if k in sub.keys()},
                }
            )
    _write_atomic(folder / ROBUST_FILE, _csv_text(rows))
    return rows


def tilt_slopes(train_slope: float, sigma: float, seed: int, blocks: int | None = None):
    """The ``blocks`` floor slopes (deg) of the tilt pass: ``train_slope + sigma * z``, ``z``
    standard normal from ``torch.Generator().manual_seed(seed)`` (the training seed: the same
    draw for every method of a seed and, scaled, for every sigma, so that methods and noise
    levels meet the same floors up to scale); ``blocks``: default
    :data:`TILT_BLOCKS`."""
    import torch

    blocks = TILT_BLOCKS if blocks is None else int(blocks)
    z = torch.randn(blocks, generator=torch.Generator().manual_seed(int(seed)), dtype=torch.float64)
    return [float(train_slope + sigma * v) for v in z]


def tilt_one(folder: Path, episodes: int, seed: int) -> list[dict[str, Any]]:
    """Evaluate the checkpoint in ``folder`` under physical noise on the terrain normal: for
    each sigma of :data:`ROBUST_TILT`, :data:`TILT_BLOCKS` blocks of ``episodes //
    TILT_BLOCKS`` episodes, block ``b`` on the slope :func:`tilt_slopes` draws (evaluation seed
    ``EVAL_SEED_OFFSET + seed + b``), both policies; the episodes are pooled and summarised
    like any evaluation (:func:`~firl_torchrl.evaluation.metrics.summarize_episodes`). Writes
    ``folder/robustness_tilt.csv`` and returns its rows."""
    import torch
    from omegaconf import OmegaConf

    from firl_torchrl.evaluation.metrics import summarize_episodes
    from firl_torchrl.recipes.compare import EVAL_SEED_OFFSET, _evaluate, load_actor

    per_block = episodes // TILT_BLOCKS
    if per_block < 1:
        raise ValueError(f"episodes={episodes}: the tilt pass needs at least {TILT_BLOCKS}.")
    actor, cfg = load_actor(folder)
    train_slope = float(cfg.task.env_kwargs.get("slope_deg", ROBUST_TRAIN_SLOPE))
    rows = []
    for sigma in ROBUST_TILT:
        slopes = tilt_slopes(train_slope, sigma, seed)  # one z draw per seed, every sigma
        pooled: dict[str, list] = {"deterministic": [], "stochastic": []}
        for b, slope in enumerate(slopes):
            c = copy.deepcopy(cfg)
            OmegaConf.set_struct(c, False)
            c.task.env_kwargs.slope_deg = slope
            ev = _evaluate(actor, c, per_block, [EVAL_SEED_OFFSET + seed + b], "both")
            for policy in pooled:
                pooled[policy].append(ev[policy]["episodes"][0])
        for policy, blocks in pooled.items():
            sub = summarize_episodes(torch.cat(blocks, 0), float(cfg.task.fall_penalty))
            rows.append(
                {
                    "method": str(cfg.method.name) if "name" in cfg.method else folder.parent.name,
                    "seed": seed,
                    "tilt_sd_deg": float(sigma),
                    "slope_min_deg": min(slopes),
                    "slope_max_deg": max(slopes),
                    "policy": policy,
                    "episodes": per_block * len(slopes),
                    **{k: float(sub[k]) for k in METRIC_COLUMNS if k in sub.keys()},
                }
            )
    _write_atomic(folder / TILT_FILE, _csv_text(rows))
    return rows


def run_robustness(root: Path, episodes: int, log=print) -> int:
    """:func:`robustness_one` and :func:`tilt_one` for every finished ``SlopedHopper-12`` run
    under ``root`` that has its checkpoint and lacks their file (resumable, each file apart);
    returns the number of runs evaluated."""
    done = 0
    for metrics in sorted((Path(root) / ROBUST_TASK).glob(f"*/seed*/{FINISHED}")):
        folder = metrics.parent
        todo = [f for f in (ROBUST_FILE, TILT_FILE) if not (folder / f).is_file()]
        if not todo:
            continue
        if not (folder / "checkpoint.pt").is_file():
            log(f"{folder}: no checkpoint.pt (trained elsewhere?): skipped")
            continue
        seed = int(folder.name.removeprefix("seed"))
        t0 = time.perf_counter()
        if ROBUST_FILE in todo:
            rows = robustness_one(folder, episodes, seed)
            det = [r for r in rows if r["policy"] == "deterministic" and r["normal_noise_deg"] == 0]
            log(
                f"{folder.relative_to(root)}: success by slope "
                + ", ".join(f"{r['slope_deg']:g}: {r['success_rate']:.2f}" for r in det)
                + f" (deterministic), {time.perf_counter() - t0:.0f} s"
            )
        if TILT_FILE in todo and ROBUST_TILT:
            t0 = time.perf_counter()
            rows = tilt_one(folder, episodes, seed)
            det = [r for r in rows if r["policy"] == "deterministic"]
            log(
                f"{folder.relative_to(root)}: success under tilt noise "
                + ", ".join(f"sigma {r['tilt_sd_deg']:g}: {r['success_rate']:.2f}" for r in det)
                + f" (deterministic), {time.perf_counter() - t0:.0f} s"
            )
        done += 1
    return done


def load_robustness(root: Path, name: str = ROBUST_FILE) -> list[dict[str, Any]]:
    """Every ``robustness.csv`` (``name``) row under ``root/SlopedHopper-12``."""
    rows = []
    for path in sorted((Path(root) / ROBUST_TASK).glob(f"*/seed*/{name}")):
        rows += _read_csv(path)
    return rows


def tilt_section(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The report's table of the tilt pass (mean ± std over seeds), or nothing without rows."""
    if not rows:
        return []
    lines = [
        "",
        "### Physical noise on the terrain normal (evaluation only)",
        "",
        f"The floor's slope drawn from N(12 deg, sigma^2) per block of episodes ({TILT_BLOCKS} "
        "blocks per run; one standard-normal draw per training seed, scaled by sigma: the same floors "
        "for every method of a seed), which the physics and "
        "so the policy see: the page's \"noise on the terrain normal\" read as the terrain's "
        "own tilt. Sigma 0 is the 12-deg row above; the slope rows there say how each policy fares "
        "on a floor far from 12 deg, which a draw of 10 blocks does meet. Mean ± std over the "
        "training seeds.",
        "",
        "| method | sigma (deg) | slopes drawn (deg) | seeds | success det. | fall det. "
        "| CVaR_0.1 cost det. | success stoch. | fall stoch. |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for (m, sd), det, sto in _by_method_and_policy(rows, ("tilt_sd_deg",)):
        lo = min(r["slope_min_deg"] for r in det)
        hi = max(r["slope_max_deg"] for r in det)
        lines.append(
            f"| {m} | {sd:g} | {lo:.1f}-{hi:.1f} | {len(det)} | " + _policy_cells(det, sto) + " |"
        )
    return lines


def _by_method_and_policy(rows: Sequence[dict[str, Any]], keys: Sequence[str]):
    """``((method, *floats of keys), deterministic rows, stochastic rows)`` per group of the
    robustness rows, methods in the page's order (:data:`SEVEN`), then by the keys."""
    groups: dict[tuple, dict[str, list]] = {}
    for r in rows:
        key = (r["method"], *(float(r[k]) for k in keys))
        groups.setdefault(key, {}).setdefault(r["policy"], []).append(r)
    order = {m: i for i, m in enumerate(SEVEN)}
    for key, by in sorted(groups.items(), key=lambda kv: (order.get(kv[0][0], 99), kv[0][1:])):
        yield key, by.get("deterministic", []), by.get("stochastic", [])


def _policy_cells(det: Sequence[dict], sto: Sequence[dict]) -> str:
    """The table cells mean ± std over seeds: success, fall, CVaR_0.1 cost of the
    deterministic policy, success and fall of the stochastic one (— without rows)."""
    cells = [
        "{:.3f} ± {:.3f}".format(*_mean_sd([r[k] for r in det]))
        for k in ("success_rate", "fall_rate", "cvar_cost")
    ]
    cells += [
        "{:.3f} ± {:.3f}".format(*_mean_sd([r[k] for r in sto])) if sto else "—"
        for k in ("success_rate", "fall_rate")
    ]
    return " | ".join(cells)


def _mean_sd(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation over seeds (0 for one seed)."""
    import statistics

    v = [float(x) for x in values]
    return statistics.fmean(v), (statistics.stdev(v) if len(v) > 1 else 0.0)


def robustness_section(rows: Sequence[dict[str, Any]], img: Path, rel_img: str, figures: bool):
    """The report's evaluation-only robustness table (mean over seeds, ± std) and figure."""
    lines = ["", "## Robustness of the 12-deg policies (evaluation only)", ""]
    if not rows:
        return lines + [
            "Not measured: `python benchmarks/reproduce.py --robustness` evaluates every "
            "finished SlopedHopper-12 run (its checkpoint) on other slopes and noise levels."
        ]
    lines += [
        "The policies trained on SlopedHopper-12, evaluated without further training on "
        "slopes 0-12 deg and with noise on the terrain normal that the Finsler cost reads "
        "(the physics and the observation do not see it: success and fall cannot move with "
        "it, only the cost). Each cell: mean ± std over the training seeds of the per-run "
        "rate (episodes per run in the file); det. = deterministic policy (the one compared "
        "with the page), stoch. = sampled actions.",
        "",
        "| method | slope (deg) | noise (deg) | seeds | success det. | fall det. | CVaR_0.1 cost det. "
        "| success stoch. | fall stoch. |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    fig_rows = []
    for (m, a, n), det, sto in _by_method_and_policy(rows, ("slope_deg", "normal_noise_deg")):
        lines.append(f"| {m} | {a:g} | {n:g} | {len(det)} | " + _policy_cells(det, sto) + " |")
        if n == 0.0 and det:
            (sr, srs), (cv, cvs) = (
                _mean_sd([r[k] for r in det]) for k in ("success_rate", "cvar_cost")
            )
            fig_rows.append(
                {
                    "method": m,
                    "slope_deg": a,
                    "success_rate": sr,
                    "success_rate_std": srs,
                    "cvar_cost": cv,
                    "cvar_cost_std": cvs,
                }
            )
    if figures and fig_rows:
        from firl_torchrl import plots

        f = plots.robustness(
            fig_rows,
            img / "results_robustness_eval.png",
            title="policies trained at 12 deg, evaluated at other slopes (deterministic)",
        )
        lines += ["", f"![robustness, evaluation only]({rel_img}/{f.name})"]
    return lines


# ------------------------------------------------------------------------- report
def _read_csv(path: Path) -> list[dict[str, Any]]:
    with open(path, encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    out = []
    for r in rows:
        d: dict[str, Any] = {}
        for k, v in r.items():
            try:
                d[k] = float(v) if v not in ("", None) else math.nan
            except ValueError:
                d[k] = v
        out.append(d)
    return out


def load_results(root: Path) -> dict[str, list[dict[str, Any]]]:
    """``{task label: [finished run records]}``; a record: ``metrics`` (the row),
    ``episodes`` (a ``[1, E]`` TensorDict) and ``history`` (rows)."""
    import torch
    from tensordict import TensorDict

    out: dict[str, list[dict[str, Any]]] = {}
    for path in sorted(Path(root).glob(f"*/*/seed*/{FINISHED}")):
        row = _read_csv(path)[0]
        row["seed"] = int(row["seed"])
        eps = _read_csv(path.parent / "episodes.csv")
        td = TensorDict(
            {
                k: torch.tensor([[e[k] for e in eps]], dtype=torch.float64)
                for k in EPISODE_COLUMNS
                if eps and k in eps[0]
            },
            [1, len(eps)],
        )
        for k in ("success", "fall"):
            td.set(k, td.get(k).bool())
        hist_path = path.parent / "history.csv"
        hist = _read_csv(hist_path) if hist_path.is_file() else []
        out.setdefault(str(row["task"]), []).append(
            {"metrics": row, "episodes": td, "history": hist}
        )
    return out


def task_table(records: Sequence[dict[str, Any]], label: str, baseline: str = "ppo"):
    """``(rows, per_seed)`` of ``firl compare``'s table (:func:`~firl_torchrl.recipes.compare.summary_rows`
    with pooled intervals) from the finished runs of one task label."""
    import torch
    from tensordict import TensorDict

    from firl_torchrl.evaluation import comparison_table
    from firl_torchrl.evaluation.tables import METRICS
    from firl_torchrl.recipes.compare import EVAL_SEED_OFFSET, pooled_intervals, summary_rows

    order = [m for m in SEVEN if any(r["metrics"]["method"] == m for r in records)]
    order += sorted({r["metrics"]["method"] for r in records} - set(order))
    evals: dict[str, list] = {}
    results = []
    for r in records:
        m = r["metrics"]
        res = TensorDict(
            {
                "seed": torch.tensor([EVAL_SEED_OFFSET + int(m["seed"])]),
                "deterministic": TensorDict({k: torch.tensor([float(m[k])]) for k in METRICS}, [1]),
            },
            [1],
        )
        res.set_non_tensor("task_id", label)
        evals.setdefault(m["method"], []).append(res)
        results.append(
            {"method": m["method"], "eval": {("deterministic", "episodes"): r["episodes"]}}
        )
    # energy (norm.) needs the baseline's run on the same seed: seeds without it get NaN
    base_seeds = {int(r["metrics"]["seed"]) for r in records if r["metrics"]["method"] == baseline}
    per_seed = []
    if baseline in evals:
        paired = {
            m: [e for e in v if int(e["seed"][0]) - EVAL_SEED_OFFSET in base_seeds]
            for m, v in evals.items()
        }
        paired = {m: v for m, v in paired.items() if v}
        per_seed = comparison_table(paired, baseline=baseline, per_seed=True)
    done = {(row["method"], int(row["seed"])) for row in per_seed}
    for m, v in evals.items():
        for e in v:
            s = int(e["seed"][0])
            if (m, s) not in done:
                per_seed.append(
                    {
                        "method": m,
                        "task": label,
                        "seed": s,
                        "energy_norm": math.nan,
                        "energy_per_metre_norm": math.nan,
                        **{k: float(e["deterministic", k][0]) for k in METRICS},
                    }
                )
    for row in per_seed:
        row["seed"] = int(row["seed"]) - EVAL_SEED_OFFSET
    distance = {
        (r["metrics"]["method"], int(r["metrics"]["seed"])): float(r["metrics"]["distance"])
        for r in records
    }
    for row in per_seed:
        row["distance"] = distance.get((row["method"], row["seed"]), math.nan)
    per_seed.sort(key=lambda r: (order.index(r["method"]), r["seed"]))
    rows = summary_rows(per_seed, order, pooled_intervals(results, order))
    for row in rows:
        d = [p["distance"] for p in per_seed if p["method"] == row["method"]]
        d = [x for x in d if not math.isnan(x)]
        row["distance"] = sum(d) / len(d) if d else math.nan
    return rows, per_seed


def _fmt(x: float, digits: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _change(a: float, b: float) -> float:
    """Relative change of ``a`` against ``b``."""
    return a / b - 1.0 if b and not math.isnan(a) and not math.isnan(b) else math.nan


def claims(tables: dict[str, tuple]) -> list[tuple[str, str, str]]:
    """The page's claims with their verdicts: ``[(claim, verdict, the numbers)]``.

    The rule: "reproduced" when the measured effect points the page's way, is at least half
    the page's size, and the two methods' 95% intervals (pooled episodes; energy: the seeds'
    min-max) do not overlap (for cost and energy also: FiRL succeeds in at least half its
    episodes and no less often than PPO); "not reproduced" otherwise; "not measured" when a run it needs
    is missing.
    """
    out = []
    hop = tables.get("SlopedHopper-12")
    rows = {r["method"]: r for r in hop[0]} if hop else {}
    per_seed = hop[1] if hop else []
    if "ppo" in rows and "firl" in rows:
        p, f = rows["ppo"], rows["firl"]
        dc = _change(f["cvar_cost_pooled"], p["cvar_cost_pooled"])
        sep = f["cvar_cost_ci_high"] < p["cvar_cost_ci_low"]
        # a lower cost from falling sooner is no reproduction: FiRL must also succeed in at
        # least half of its episodes and no less often than PPO
        works = f["success_rate_pooled"] >= max(0.5, p["success_rate_pooled"])
        moves = (
            f" FiRL travels {_fmt(f['distance'], 2)} m, PPO {_fmt(p['distance'], 2)} m (mean "
            f"over seeds); success {f['success_rate_pooled']:.0%} and "
            f"{p['success_rate_pooled']:.0%}"
            + (
                ""
                if works
                else ": FiRL succeeds in under half its episodes, so the lower "
                "cost is not the page's effect"
            )
            + "."
        )
        ok = dc <= -0.35 / 2 and sep and works
        out.append(
            (
                "SlopedHopper-12: CVaR_0.1 tail cost about -35% against PPO",
                "reproduced" if ok else "not reproduced",
                f"FiRL {_fmt(f['cvar_cost_pooled'])} [{_fmt(f['cvar_cost_ci_low'])}, "
                f"{_fmt(f['cvar_cost_ci_high'])}] against PPO {_fmt(p['cvar_cost_pooled'])} "
                f"[{_fmt(p['cvar_cost_ci_low'])}, {_fmt(p['cvar_cost_ci_high'])}]: "
                f"{dc:+.0%} (the episode cost sum F dt + fall penalty; the page attributes "
                "its tail to impact forces: CVaR_0.1 impact here "
                f"{_fmt(f.get('cvar_impact', math.nan), 1)} against "
                f"{_fmt(p.get('cvar_impact', math.nan), 1)}, "
                f"{_change(f.get('cvar_impact', math.nan), p.get('cvar_impact', math.nan)):+.0%})."
                + moves,
            )
        )
        en = [r["energy_norm"] for r in per_seed if r["method"] == "firl"]
        en = [x for x in en if not math.isnan(x)]
        de = f["energy_norm"] - 1.0
        ok = bool(en) and de <= -0.15 / 2 and max(en) < 1.0 and works
        out.append(
            (
                "SlopedHopper-12: total energy about -15% against PPO",
                "reproduced" if ok else "not reproduced",
                f"FiRL's energy / PPO's (same seed) {_fmt(f['energy_norm'])} ± "
                f"{_fmt(f['energy_norm_std'])} over {len(en)} seed{'s' * (len(en) != 1)} "
                f"({de:+.0%}; per seed "
                f"{', '.join(_fmt(x) for x in en)})." + moves,
            )
        )
        ps, fs = p["success_rate_pooled"], f["success_rate_pooled"]
        page_p, page_f = PAGE_MUJOCO["ppo"][0] / 100, PAGE_MUJOCO["firl"][0] / 100
        near = abs(ps - page_p) <= 0.10 and abs(fs - page_f) <= 0.10
        sep = f["success_rate_ci_low"] > p["success_rate_ci_high"]
        out.append(
            (
                SUCCESS_CLAIM,
                "reproduced" if near and sep else "not reproduced",
                f"PPO {ps:.1%} [{p['success_rate_ci_low']:.1%}, {p['success_rate_ci_high']:.1%}], "
                f"FiRL {fs:.1%} [{f['success_rate_ci_low']:.1%}, {f['success_rate_ci_high']:.1%}] "
                "(the criterion: each within 10 points of the page and FiRL's interval above PPO's)",
            )
        )
    else:
        for c in (
            "SlopedHopper-12: CVaR_0.1 tail cost about -35% against PPO",
            "SlopedHopper-12: total energy about -15% against PPO",
            SUCCESS_CLAIM,
        ):
            out.append((c, "not measured", "needs finished ppo and firl runs on SlopedHopper-12"))
    if "ppo" in rows and "cvar_ppo" in rows:
        p, c = rows["ppo"], rows["cvar_ppo"]
        # a method that falls in most episodes reduces no risk (its lower cost: shorter falls)
        lower_risk = c["cvar_cost_ci_high"] < p["cvar_cost_ci_low"] and c["fall_rate_pooled"] < 0.5
        slower = c["distance"] < p["distance"]
        out.append(
            (
                "CVaR-PPO is more conservative than PPO (less risk, less progress)",
                "reproduced" if lower_risk and slower else "not reproduced",
                f"CVaR_0.1 cost {_fmt(c['cvar_cost_pooled'])} [{_fmt(c['cvar_cost_ci_low'])}, "
                f"{_fmt(c['cvar_cost_ci_high'])}] against PPO's {_fmt(p['cvar_cost_pooled'])} "
                f"[{_fmt(p['cvar_cost_ci_low'])}, {_fmt(p['cvar_cost_ci_high'])}]; distance "
                f"along the slope {_fmt(c['distance'], 2)} m against {_fmt(p['distance'], 2)} m "
                f"(mean over seeds); success {c['success_rate_pooled']:.1%} against "
                f"{p['success_rate_pooled']:.1%}; fall {c['fall_rate_pooled']:.0%} against "
                f"{p['fall_rate_pooled']:.0%} (reproduced also needs CVaR-PPO to fall in under "
                "half its episodes)",
            )
        )
    else:
        out.append(
            (
                "CVaR-PPO is more conservative than PPO (less risk, less progress)",
                "not measured",
                "needs finished ppo and cvar_ppo runs on SlopedHopper-12",
            )
        )
    return out


#: the stress test's seeds per method: a target is judged only on all of them
STRESS_SEEDS = (0, 1, 2)


def _goal_seeds(per_seed: Sequence[dict[str, Any]], method: str) -> tuple[int, int]:
    """``(seeds that reach the goal, seeds finished)`` of a method: a seed reaches it when its
    deterministic success rate is at least ``REACH_MIN`` (5%), the tables' "reaches the goal"
    column (:data:`firl_torchrl.recipes.compare.REACH_MIN`)."""
    from firl_torchrl.recipes.compare import REACH_MIN

    rs = [r for r in per_seed if r["method"] == method and int(r["seed"]) in STRESS_SEEDS]
    return sum(float(r["success_rate"]) >= REACH_MIN for r in rs), len(rs)


def stress_claims(tables: dict[str, tuple]) -> list[tuple[str, str, str]]:
    """The stress test's targets (issue 42's acceptance, fixed before its firl runs):
    ``[(target, verdict, the numbers)]``, verdict ``met`` / ``not met`` / ``not measured``
    (a method without all of :data:`STRESS_SEEDS` finished).

    * on each ``-wind`` task, firl reaches the goal on at least as many seeds as ppo (a seed
      reaches it when its success rate is at least 5%, as the tables count it) and its
      pooled success is at least ppo's;
    * on SlopedHopper-12-wind, firl's CVaR_0.1 cost at most 0.65x ppo's with the 95%
      intervals apart, and its energy at most 0.85x ppo's (the seeds' mean of firl / ppo on
      the same seed);
    * the shaping rule (``task.cost_rule: auto``, docs/notes/2026-12-25_auto-shaping.md): on
      SlopedWalker2d-5-wind, ppo_finsler and firl each reach the goal on at least as many
      seeds as ppo.

    Examples:
        >>> stress_claims({})[0][1]
        'not measured'
    """
    out = []
    n = len(STRESS_SEEDS)

    def counts(label, methods):
        rows = {r["method"]: r for r in tables[label][0]} if label in tables else {}
        per_seed = tables[label][1] if label in tables else []
        seeds = {m: _goal_seeds(per_seed, m) for m in methods}
        missing = [f"{m} {seeds[m][1]} of {n}" for m in methods if seeds[m][1] < n]
        return rows, seeds, missing

    for task in STRESS_TASKS:
        target = (
            f"{task}: firl reaches the goal on at least as many seeds as ppo, and its pooled "
            "success is at least ppo's"
        )
        rows, seeds, missing = counts(task, ("ppo", "firl"))
        if missing:
            out.append((target, "not measured", "seeds finished: " + ", ".join(missing)))
            continue
        p, f = rows["ppo"], rows["firl"]
        ok = seeds["firl"][0] >= seeds["ppo"][0] and (
            f["success_rate_pooled"] >= p["success_rate_pooled"]
        )
        out.append(
            (
                target,
                "met" if ok else "not met",
                f"firl reaches it on {seeds['firl'][0]} of {n} seeds, ppo on "
                f"{seeds['ppo'][0]} of {n}; pooled success firl "
                f"{f['success_rate_pooled']:.1%} [{f['success_rate_ci_low']:.1%}, "
                f"{f['success_rate_ci_high']:.1%}], ppo {p['success_rate_pooled']:.1%} "
                f"[{p['success_rate_ci_low']:.1%}, {p['success_rate_ci_high']:.1%}]",
            )
        )
    task = "SlopedHopper-12-wind"
    rows, seeds, missing = counts(task, ("ppo", "firl"))
    for target in (
        f"{task}: firl's CVaR_0.1 cost at most 0.65x ppo's, the intervals apart",
        f"{task}: firl's energy at most 0.85x ppo's",
    ):
        if missing:
            out.append((target, "not measured", "seeds finished: " + ", ".join(missing)))
            continue
        p, f = rows["ppo"], rows["firl"]
        if "CVaR" in target:
            ratio = f["cvar_cost_pooled"] / p["cvar_cost_pooled"]
            ok = ratio <= 0.65 and f["cvar_cost_ci_high"] < p["cvar_cost_ci_low"]
            nums = (
                f"firl {_fmt(f['cvar_cost_pooled'])} [{_fmt(f['cvar_cost_ci_low'])}, "
                f"{_fmt(f['cvar_cost_ci_high'])}] against ppo {_fmt(p['cvar_cost_pooled'])} "
                f"[{_fmt(p['cvar_cost_ci_low'])}, {_fmt(p['cvar_cost_ci_high'])}]: "
                f"{ratio:.2f}x (the tail holds the long successful walks on this task: "
                "docs/notes/2026-12-25_head-features.md)"
            )
        else:
            ratio = f["energy_norm"]
            ok = ratio <= 0.85
            nums = f"firl / ppo on the same seed: {_fmt(ratio)} ± {_fmt(f['energy_norm_std'])}"
        out.append((target, "met" if ok else "not met", nums))
    task = "SlopedWalker2d-5-wind"
    target = (
        f"{task}, the shaping rule: ppo_finsler and firl each reach the goal on at least as "
        "many seeds as ppo"
    )
    rows, seeds, missing = counts(task, ("ppo", "ppo_finsler", "firl"))
    if missing:
        out.append((target, "not measured", "seeds finished: " + ", ".join(missing)))
    else:
        ok = all(seeds[m][0] >= seeds["ppo"][0] for m in ("ppo_finsler", "firl"))
        out.append(
            (
                target,
                "met" if ok else "not met",
                ", ".join(f"{m} {seeds[m][0]} of {n}" for m in ("ppo", "ppo_finsler", "firl")),
            )
        )
    return out


def _page_table(rows: Sequence[dict[str, Any]], label: str) -> str:
    """Ours beside the page's numbers (the page gives MuJoCo aggregates, Spot ramp rows)."""
    by = {r["method"]: r for r in rows}
    ppo_cvar = by.get("ppo", {}).get("cvar_cost_pooled", math.nan)
    if label == "SpotRamp":
        lines = [
            "| method | success here | page | energy/m (norm.) here | page | CVaR_0.1 / PPO's here | page | fall here | page |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        ppo_epm = by.get("ppo", {}).get("energy_per_metre", math.nan)
        for m, r in by.items():
            pg = PAGE_SPOT_RAMP.get(m)
            lines.append(
                f"| {m} | {r['success_rate_pooled']:.1%} | {pg[0] if pg else '—'}% | "
                f"{_fmt(r['energy_per_metre'] / ppo_epm if ppo_epm else math.nan, 2)} | "
                f"{pg[1]:.2f} | "
                f"{_fmt(r['cvar_cost_pooled'] / ppo_cvar if ppo_cvar else math.nan, 2)} | "
                f"{pg[2] / 1.40:.2f} | {r['fall_rate_pooled']:.1%} | {pg[3] if pg else '—'}% |"
                if pg
                else f"| {m} | {r['success_rate_pooled']:.1%} | — | — | — | — | — | — | — |"
            )
        return "\n".join(lines)
    lines = [
        "| method | success here | page | energy (norm.) here | page | CVaR_0.1 / PPO's here | page |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for m, r in by.items():
        pg = PAGE_MUJOCO.get(m)
        rel = r["cvar_cost_pooled"] / ppo_cvar if ppo_cvar else math.nan
        lines.append(
            f"| {m} | {r['success_rate_pooled']:.1%} | {f'{pg[0]}%' if pg else '—'} | "
            f"{_fmt(r.get('energy_norm', math.nan), 2)} | {f'{pg[1]:.2f}' if pg else '—'} | "
            f"{_fmt(rel, 2)} | {f'{pg[2] / 1.50:.2f}' if pg else '—'} |"
        )
    return "\n".join(lines)


def _vs(r: dict[str, Any], p: dict[str, Any], key: str) -> str:
    """``higher`` / ``lower`` when the two 95% intervals of ``key`` separate, else ``within
    the intervals``."""
    if r[f"{key}_ci_low"] > p[f"{key}_ci_high"]:
        return "higher, the intervals separate"
    if r[f"{key}_ci_high"] < p[f"{key}_ci_low"]:
        return "lower, the intervals separate"
    return "the intervals overlap"


def reading(rows: Sequence[dict[str, Any]], label: str) -> str:
    """One paragraph on the task, read from the numbers: every method against PPO."""
    by = {r["method"]: r for r in rows}
    p = by.get("ppo")
    if p is None:
        return "No finished PPO run on this task: nothing is compared."
    seeds = sorted({int(r["seeds"]) for r in rows})
    parts = [
        f"PPO: success {p['success_rate_pooled']:.1%}, fall {p['fall_rate_pooled']:.1%}, "
        f"CVaR_0.1 cost {p['cvar_cost_pooled']:.2f}."
    ]
    for m, r in by.items():
        if m == "ppo":
            continue
        en = r.get("energy_norm", math.nan)
        parts.append(
            f"{m}: success {r['success_rate_pooled']:.1%} ({_vs(r, p, 'success_rate')}), "
            f"CVaR_0.1 cost {_change(r['cvar_cost_pooled'], p['cvar_cost_pooled']):+.0%} "
            f"({_vs(r, p, 'cvar_cost')}), energy "
            + (f"{en - 1.0:+.0%}" if not math.isnan(en) else "n/a")
            + " of PPO's."
        )
    caveat = (
        f" Seeds per method: {', '.join(map(str, seeds))}; the intervals are over evaluation "
        "episodes of the trained policies, not over training seeds."
    )
    return " ".join(parts) + caveat


def _budget(records: Sequence[dict[str, Any]]) -> str:
    spot = any(str(r["metrics"]["task_id"]).startswith("Spot") for r in records)
    page = "the page: Isaac Sim, its budget not given" if spot else "the page: 1,000,000"
    frames = sorted({int(r["metrics"]["frames"]) for r in records})
    eps = sorted({int(r["metrics"]["episodes"]) for r in records})
    return (
        f"{' / '.join(f'{f:,}' for f in frames)} frames per run ({page}), "
        f"{' / '.join(map(str, eps))} evaluation episodes per run"
    )


#: what a run without the ``obs_norm`` column trained on: the recipes before 2026-12-25
OLD_RECIPE = (
    "the recipes before 2026-12-25: raw observations (no `task.obs_norm`), and firl with its "
    "DirectionalTerrain entropy bonus 0.03"
)
#: what a run with ``obs_norm = 1`` trained on
NEW_RECIPE = (
    "the recipes of 2026-12-25 on: observations normalised (`task.obs_norm`, TorchRL's "
    "VecNormV2), firl's entropy bonus the task's (`task.firl`, 0 on MuJoCo)"
)
#: what a shaping run with ``obs_norm = 1`` and ``cost_rule = auto`` trained on
AUTO_RECIPE = (
    NEW_RECIPE + ", the shaping coefficient by `task.cost_rule=auto` (the shaping held at "
    "`task.cost_fraction` 0.2 of the task reward's running scale)"
)


def recipe_line(records: Sequence[dict[str, Any]]) -> str:
    """Which recipe the runs of a table trained on (a table never mixes them silently).

    Examples:
        >>> recipe_line([{"metrics": {"method": "ppo"}}])[:39]
        'Recipe: the recipes before 2026-12-25: '
    """
    kinds = {}
    for r in records:
        new = str(r["metrics"].get("obs_norm", "")).strip() in ("1", "1.0")
        kind = NEW_RECIPE if new else OLD_RECIPE
        if new and str(r["metrics"].get("cost_rule", "")).strip() == "auto":
            kind = AUTO_RECIPE
        kinds.setdefault(kind, set()).add(r["metrics"]["method"])
    if len(kinds) == 1:
        return f"Recipe: {next(iter(kinds))}."
    parts = [f"{', '.join(sorted(ms))}: {k}" for k, ms in kinds.items()]
    return "Recipes (mixed, by method): " + "; ".join(parts) + "."


def stochastic_table(records: Sequence[dict[str, Any]], order: Sequence[str]) -> list[str]:
    """The stochastic policy's metrics of the runs (the ``stochastic_*`` columns of
    ``metrics.csv``): mean ± std over seeds per method, beside the deterministic table."""
    cols = ("success_rate", "fall_rate", "cvar_cost", "cvar_impact", "energy")
    have = [r for r in records if f"{STOCHASTIC}success_rate" in r["metrics"]]
    if not have:
        return []
    lines = [
        "",
        "The stochastic policy (sampled actions, as in training; the same evaluation seeds and "
        "episode count), mean ± std over seeds of each run's rate:",
        "",
        "| method | seeds | success | fall | CVaR_0.1 cost | CVaR_0.1 impact | energy (J) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for m in order:
        rs = [r["metrics"] for r in have if r["metrics"]["method"] == m]
        if not rs:
            continue
        cells = []
        for k in cols:
            mean, sd = _mean_sd([r[STOCHASTIC + k] for r in rs])
            cells.append(f"{mean:.3f} ± {sd:.3f}")
        lines.append(f"| {m} | {len(rs)} | " + " | ".join(cells) + " |")
    return lines


def shaped_returns(episodes, cost_coef: float, dt: float, fall_penalty: float | None = None):
    """The shaping methods' training reward summed over each evaluation episode.

    ``G~ = G - (cost_coef / dt) * (sum_t F_t dt + fall_penalty * fall)``: the task return
    ``G`` (``return``, unshaped in evaluation) less what FinslerTransform (``reward_coef =
    cost_coef``, per step ``cost_coef * F_t``) and, when the task sets ``fall_cost``, FallCost
    take off in training (``fall_penalty=None``: no fall term). ``episodes``: a TensorDict with
    ``return``, ``finsler_cost`` and ``fall`` (``[..., E]``); returns ``[..., E]``.
    """
    cost = episodes.get("finsler_cost").double()
    if fall_penalty is not None:
        cost = cost + float(fall_penalty) * episodes.get("fall").double()
    return episodes.get("return").double() - float(cost_coef) / float(dt) * cost


def objective_table(records: Sequence[dict[str, Any]], task_id: str, order: Sequence[str]):
    """Every method's deterministic episodes scored by the shaping methods' training reward
    (:func:`shaped_returns` with the task's ``cost_coef``, ``dt`` and fall term): per seed, the
    mean and the lower CVaR_0.1 over its episodes. A shaping method that scores below another
    method's policy on its own reward has not found the best policy it could; lines, ``[]``
    for a task without shaping."""
    from firl_torchrl.envs import make_env
    from firl_torchrl.recipes import compose
    from firl_torchrl.risk import cvar
    from firl_torchrl.transforms.energy import env_dt

    task = compose([f"task={task_id}"]).task
    coef = float(task.cost_coef)
    if coef <= 0:
        return []
    env = make_env(task_id)
    try:
        dt = env_dt(env)
    finally:
        env.close()
    fall = float(task.fall_penalty) if task.get("fall_cost") else None
    lines = [
        "",
        f"Scored by the shaping methods' training reward, `G - cost_coef / dt * "
        f"(sum F dt{' + fall_penalty * fall' if fall is not None else ''})` with cost_coef "
        f"{coef:g} and dt {dt:g} s (reproduce.shaped_returns), per seed over its deterministic "
        "episodes: the mean, and the mean of the worst 10% (a static proxy of the nested "
        "CVaR_0.1 that firl optimises):",
        "",
        "| method | mean shaped return per seed | worst-10% shaped return per seed |",
        "| --- | --- | --- |",
    ]
    for m in order:
        rs = sorted(
            (r for r in records if r["metrics"]["method"] == m), key=lambda r: r["metrics"]["seed"]
        )
        if not rs:
            continue
        g = [shaped_returns(r["episodes"], coef, dt, fall)[0] for r in rs]
        seeds = [int(r["metrics"]["seed"]) for r in rs]
        mean = ", ".join(f"{float(x.mean()):.0f} (s{k})" for x, k in zip(g, seeds))
        tail = ", ".join(f"{float(cvar(x, 0.1, 'lower')):.0f} (s{k})" for x, k in zip(g, seeds))
        lines.append(f"| {m} | {mean} | {tail} |")
    return lines


def _git_head() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
    except OSError:
        return "unknown"


def report(
    root: Path = RESULTS,
    path: Path = REPORT,
    img: Path = IMG,
    grids: Iterable[str] = GRIDS,
    figures: bool = True,
) -> Path:
    """Write ``docs/results.md`` from the finished runs under ``root`` (see the module doc)."""
    from firl_torchrl import plots
    from firl_torchrl.recipes.compare import to_markdown

    data = load_results(root)
    rel_img = os.path.relpath(img, path.parent)
    tables = {label: task_table(recs, label) for label, recs in data.items()}
    lines = [
        "# The MuJoCo reproduction of the FiRL page's table",
        "",
        "Every number on this page is regenerated from the per-run CSVs under "
        "`benchmarks/results/` by",
        "",
        "```bash",
        "python benchmarks/reproduce.py --report",
        "```",
        "",
        "and the runs themselves by `python benchmarks/reproduce.py --grid <grid> --frames <N>` "
        "for the grids `hopper`, `walker_cheetah`, `slope`, `noise`, `spot` and `walker_entropy` (resumable: a "
        "finished run is skipped, a stopped one resumes from its checkpoint). Each run: the "
        "recipe `method=<m> task=<t> seed=<k> collector.total_frames=<N>` (the MuJoCo PPO "
        "defaults: 2,048 frames per batch, 10 epochs, minibatch 64), evaluated like "
        "`firl compare`: the deterministic policy, evaluation seed 10,000 + k, the task's "
        "Finsler weights and fall penalty for every method; the stochastic policy on the same "
        "seeds beside it (the page is compared with the deterministic one, decided before any "
        "FiRL number of the grid: docs/notes/2026-12-23_mujoco-pilot.md). "
        f"Generated at commit `{_git_head()}` on this machine's CPU.",
        "",
        "The page's reference numbers ([reference.md](reference.md)) are MuJoCo "
        "aggregates over SlopedHopper-12, Walker2d-5 and HalfCheetah-5 in units we do not have; "
        "beside our per-task numbers we show them as given (success, energy normalised to PPO) "
        "and the page's CVaR_0.1 divided by its PPO's (1.50), against ours divided by our PPO's.",
        "",
        "## The page's claims",
        "",
        "| claim | verdict | the numbers |",
        "| --- | --- | --- |",
    ]
    for claim, verdict, nums in claims(tables):
        lines.append(f"| {claim} | **{verdict}** | {nums} |")
    lines += [
        "",
        'Rule: "reproduced" when the measured effect points the page\'s way, is at least half '
        "the page's size, and the two methods' 95% intervals (pooled episodes; energy: every "
        "seed's ratio) do not overlap, and for cost and energy FiRL succeeds in at least half "
        "its episodes and no less often than PPO (a lower cost from falling sooner is not the "
        "page's effect); for the success claim, each rate within 10 points of "
        "the page's and FiRL's interval above PPO's; \"not measured\" when a run is missing.",
    ]
    lines += [
        "",
        "## The stress test's targets",
        "",
        "The `-wind` tasks (gusts along the slope, docs/tasks.md), 3 seeds x 1M frames each, "
        "the deterministic policy; the targets were fixed before any firl run on them.",
        "",
        "| target | verdict | the numbers |",
        "| --- | --- | --- |",
    ]
    for target, verdict, nums in stress_claims(tables):
        lines.append(f"| {target} | **{verdict}** | {nums} |")
    hop = data.get("SlopedHopper-12", [])
    short = sorted({int(r["metrics"]["frames"]) for r in hop if r["metrics"]["frames"] < 1e6})
    if short:
        lines += [
            "",
            f"The SlopedHopper-12 runs trained {', '.join(f'{f:,}' for f in short)} frames, "
            "not the page's 1,000,000: a verdict here is about that budget, and \"not "
            'reproduced" says that this budget does not show the claim, not that 1M frames '
            "would not.",
        ]
    order = [
        "SlopedHopper-12",
        "SlopedWalker2d-5",
        "SlopedHalfCheetah-5",
        *STRESS_TASKS,
        "SpotRamp",
    ]
    labels = [lb for lb in order if lb in data] + sorted(
        lb
        for lb in data
        if lb not in order and not any(t in lb for t in ("-slope", "-noise", ENTROPY_LABEL))
    )
    for label in labels:
        rows, per_seed = tables[label]
        recs = data[label]
        seeds = sorted({int(r["metrics"]["seed"]) for r in recs})
        lines += ["", f"## {label}", "", f"Budget: {_budget(recs)}.", "", recipe_line(recs), ""]
        table = to_markdown(rows, label, seeds, "ppo").replace(
            "(comparison.csv: every column's mean ± std over seeds; runs.csv: per seed)",
            f"(per run: benchmarks/results/{label}/<method>/seed<k>/metrics.csv)",
        )
        lines.append(table)
        if label in PAGE_TASKS:
            lines += ["", "Beside the page:", "", _page_table(rows, label)]
        lines += ["", "Read from the numbers: " + reading(rows, label)]
        lines += stochastic_table(recs, [r["method"] for r in rows])
        lines += objective_table(
            recs, str(recs[0]["metrics"]["task_id"]), [r["method"] for r in rows]
        )
        lines += ["", _missing_line(label, recs, grids, root)]
        if figures:
            slug = label.replace("/", "_")
            hist = {}
            for r in recs:
                if r["history"]:
                    hist.setdefault(r["metrics"]["method"], []).append(r["history"])
            order_m = [r["method"] for r in rows]
            hist = {m: hist[m] for m in order_m if m in hist}
            if hist:
                f = plots.learning_curves(
                    hist, img / f"results_{slug}_learning_curves.png", title=label
                )
                lines += ["", f"![learning curves]({rel_img}/{f.name})"]
            if any(not math.isnan(r.get("energy_norm", math.nan)) for r in per_seed):
                ps = [r for r in per_seed if not math.isnan(r["energy_norm"])]
                f = plots.pareto(ps, img / f"results_{slug}_pareto.png", title=label, summary=rows)
                lines += ["", f"![Pareto]({rel_img}/{f.name})"]
    lines += robustness_section(load_robustness(root), img, rel_img, figures)
    lines += tilt_section(load_robustness(root, TILT_FILE))
    lines += _sweep_sections(data, tables, img, rel_img, figures)
    lines += _entropy_section(data)
    absent = []
    for g in grids:
        if g == "smoke":
            continue
        labels_g = list(dict.fromkeys(r.label for r in GRIDS[g].runs()))
        empty = [lb for lb in labels_g if lb not in data]
        if empty:
            absent.append(
                f"- `--grid {g}`: {', '.join(empty)} (no finished run; "
                f"{len(GRIDS[g].runs())} runs in the grid)"
            )
    if absent:
        lines += ["", "## Not measured yet", "", *absent]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _missing_line(label: str, recs, grids: Iterable[str], root: Path) -> str:
    done = {(r["metrics"]["method"], int(r["metrics"]["seed"])) for r in recs}
    missing = []
    for g in grids:
        for run in GRIDS[g].runs():
            if run.label == label and (run.method, run.seed) not in done:
                missing.append(f"{run.method}/seed{run.seed} ({run_state(run, root)})")
    if not missing:
        return "Every run of its grid finished."
    return "Not yet finished (not in the table): " + ", ".join(missing) + "."


def _entropy_section(data: dict[str, list[dict[str, Any]]]) -> list[str]:
    """firl on SlopedWalker2d-5 with its entropy bonus (the grid's runs) and without it (the
    ``walker_entropy`` grid), per seed: both policies' success and falls, the distance, and the
    policy's entropy at the last training iteration."""
    title = "## Diagnostic: firl on SlopedWalker2d-5 without its entropy bonus"
    if ENTROPY_LABEL not in data:
        return ["", title, "", "Not measured: no run of the `walker_entropy` grid finished."]
    from firl_torchrl.recipes import compose

    base = [r for r in data.get("SlopedWalker2d-5", []) if r["metrics"]["method"] == "firl"]
    # the calm grid's firl runs trained with the bonus every task then had: the one the
    # DirectionalTerrain tasks keep (task.firl); since 2026-12-25 the MuJoCo tasks' is 0
    coeff = f"{compose(['method=firl', 'task=DirectionalTerrain']).method.loss.entropy_coeff:g}"
    lines = [
        "",
        title,
        "",
        f"The calm grid's firl runs trained with `method.loss.entropy_coeff={coeff}` (set on "
        "DirectionalTerrain, then applied to every task; since 2026-12-25 the MuJoCo tasks' "
        "firl recipe uses 0, `task.firl.entropy_coeff`); ppo and ppo_finsler train with 0. The "
        "`walker_entropy` grid reruns firl with 0, the rest unchanged, at the same frames and "
        "evaluation seeds. Per seed:",
        "",
        "| entropy_coeff | seed | success | fall | distance (m) | stochastic success | "
        "stochastic fall | final policy entropy |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for c, recs in ((coeff, base), ("0", data[ENTROPY_LABEL])):
        for r in sorted(recs, key=lambda r: int(r["metrics"]["seed"])):
            m = r["metrics"]
            ent = [h.get("train/entropy", "") for h in r["history"]]
            ent = [float(e) for e in ent if e not in ("", None)]
            lines.append(
                f"| {c} | {m['seed']} | {float(m['success_rate']):.3f} | "
                f"{float(m['fall_rate']):.3f} | {float(m['distance']):.2f} | "
                f"{float(m[STOCHASTIC + 'success_rate']):.3f} | "
                f"{float(m[STOCHASTIC + 'fall_rate']):.3f} | "
                + (f"{ent[-1]:.2f} |" if ent else "- |")
            )
    return lines


def _sweep_sections(data, tables, img: Path, rel_img: str, figures: bool) -> list[str]:
    from firl_torchrl import plots

    lines = []
    for key, title, prefix, unit in (
        (
            "slope_deg",
            "Slope sweep (the page's robustness figure)",
            "SlopedHopper-slope",
            "slope (deg)",
        ),
        (
            "normal_noise_deg",
            "Perception noise on the terrain normal",
            "SlopedHopper-12-noise",
            "sigma (deg)",
        ),
    ):
        labels = [lb for lb in data if lb.startswith(prefix)]
        if not labels:
            lines += ["", f"## {title}", "", "Not measured: no run of this grid finished."]
            continue
        rows = []
        for lb in labels:
            x = float(data[lb][0]["metrics"][key])
            for r in tables[lb][0]:
                rows.append({**r, key: x, "slope_deg": x})
        rows.sort(key=lambda r: (r["method"], r[key]))
        recs = [r for lb in labels for r in data[lb]]
        lines += ["", f"## {title}", "", f"Budget: {_budget(recs)}.", ""]
        head = f"| method | {unit} | seeds | success [95% CI] | fall [95% CI] | CVaR_0.1 cost [95% CI] |"
        if key == "normal_noise_deg":
            head += " page (FiRL success) |"
        lines += [head, "|" + " --- |" * (head.count("|") - 1)]
        for r in rows:
            cell = (
                f"| {r['method']} | {r[key]:g} | {r['seeds']} | "
                f"{r['success_rate_pooled']:.3f} [{r['success_rate_ci_low']:.3f}, {r['success_rate_ci_high']:.3f}] | "
                f"{r['fall_rate_pooled']:.3f} [{r['fall_rate_ci_low']:.3f}, {r['fall_rate_ci_high']:.3f}] | "
                f"{r['cvar_cost_pooled']:.3f} [{r['cvar_cost_ci_low']:.3f}, {r['cvar_cost_ci_high']:.3f}] |"
            )
            if key == "normal_noise_deg":
                pg = PAGE_NOISE.get(r[key]) if r["method"] == "firl" else None
                cell += f" {f'{pg}%' if pg else '—'} |"
            lines.append(cell)
        if figures and key == "slope_deg":
            fig_rows = [
                {
                    "method": r["method"],
                    "slope_deg": r[key],
                    "success_rate": r["success_rate"],
                    "success_rate_std": r["success_rate_std"],
                    "cvar_cost": r["cvar_cost"],
                    "cvar_cost_std": r["cvar_cost_std"],
                }
                for r in rows
            ]
            f = plots.robustness(
                fig_rows, img / "results_slope_robustness.png", title="SlopedHopper"
            )
            lines += ["", "Mean ± std over seeds:", "", f"![robustness]({rel_img}/{f.name})"]
    return lines


# ---------------------------------------------------------------------------- CLI
def _seeds(text: str) -> list[int]:
    try:
        return [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--seeds must be comma-separated integers, e.g. 0,1,2; got {text!r}"
        ) from None


def _methods(text: str) -> list[str]:
    return [m.strip() for m in text.split(",") if m.strip()]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--grid", choices=sorted(GRIDS), help="the grid to run (or list)")
    p.add_argument("--frames", type=int, help="frames per run (default: the grid's)")
    p.add_argument("--seeds", type=_seeds, help="comma-separated seeds (default: the grid's)")
    p.add_argument(
        "--methods", type=_methods, help="comma-separated methods of the grid (default: all)"
    )
    p.add_argument("--jobs", type=int, default=1, help="local processes (default 1)")
    p.add_argument("--ray", metavar="ADDRESS", help="run on a Ray cluster: auto, ray://..., local")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per run")
    p.add_argument("--out", type=Path, default=RESULTS, help="results root")
    p.add_argument("--override", action="append", default=[], help="extra hydra override")
    p.add_argument("--list", action="store_true", help="list the grid's runs and their state")
    p.add_argument("--report", action="store_true", help="write docs/results.md from the CSVs")
    p.add_argument(
        "--robustness",
        action="store_true",
        help="evaluate every finished SlopedHopper-12 run on other slopes and noise (no training)",
    )
    p.add_argument("--report-path", type=Path, default=REPORT)
    p.add_argument("--img", type=Path, default=IMG, help="the report's figure folder")
    a = p.parse_args(argv)
    if a.report:
        print(report(a.out, a.report_path, a.img))
        return 0
    if a.robustness:
        n = run_robustness(a.out, a.episodes, log=lambda s: print(s, flush=True))
        print(f"{n} runs evaluated for robustness")
        return 0
    if not a.grid:
        p.error("give --grid <name> (or --report)")
    if a.jobs < 1 or a.episodes < 1 or (a.frames is not None and a.frames < 1):
        p.error("--jobs, --episodes and --frames must be positive integers")
    g = GRIDS[a.grid]
    runs = g.runs(a.seeds)
    if a.methods:
        unknown = sorted(set(a.methods) - set(g.methods))
        if unknown:
            p.error(f"--methods {','.join(unknown)}: not in grid {a.grid} {list(g.methods)}")
        runs = [r for r in runs if r.method in a.methods]
    frames = a.frames or g.frames
    if a.list:
        for r in runs:
            print(f"{r.name}: {run_state(r, a.out)}")
        return 0
    print(f"grid {a.grid}: {len(runs)} runs at {frames:,} frames -> {a.out}", flush=True)
    run_grid(
        runs,
        a.out,
        frames,
        a.episodes,
        a.jobs,
        a.ray,
        a.override,
        log=lambda s: print(s, flush=True),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
