r"""``compare``: train several methods x seeds on one task, evaluate, tabulate and plot.

For every (method, seed): ``train(compose([method=..., task=..., seed=...] + overrides))``,
then :func:`firl_torchrl.evaluation.evaluate` of the trained actor (deterministic mode,
``episodes`` episodes, evaluation seed ``10_000 + seed`` shared by all methods: common
random numbers), with the task's Finsler weights and fall penalty for every method. The
table (:func:`summary_rows`) gives success, fall, energy normalised to the baseline method
on the same seed, energy per metre, CVaR_0.1 of the episode cost and of the peak impact
force, as mean ± std over the seeds. Files: ``comparison.csv``, ``comparison.md``,
``runs.csv`` (per seed), and the PNG figures of :mod:`firl_torchrl.plots`.
"""

from __future__ import annotations

import csv
import math
import multiprocessing as mp
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

__all__ = [
    "CompareResult",
    "EVAL_SEED_OFFSET",
    "compare",
    "evaluate_checkpoint",
    "job_order",
    "load_actor",
    "rollout_paths",
    "run_one",
    "summary_rows",
]

#: evaluation seed of training seed ``s``: ``EVAL_SEED_OFFSET + s``
EVAL_SEED_OFFSET = 10_000
#: columns of the comparison table: (label, metric key of comparison_table rows)
COLUMNS = (
    ("success", "success_rate"),
    ("fall", "fall_rate"),
    ("energy (norm.)", "energy_norm"),
    ("energy/m", "energy_per_metre"),
    ("CVaR_0.1 cost", "cvar_cost"),
    ("CVaR_0.1 impact", "cvar_impact"),
)


@dataclass
class CompareResult:
    """Rows (mean ± std over seeds), per-seed rows, the Markdown table and written files."""

    rows: list[dict[str, Any]]
    per_seed: list[dict[str, Any]]
    markdown: str
    files: list[Path] = field(default_factory=list)
    histories: dict[str, list[list[dict[str, float]]]] = field(default_factory=dict)


def load_actor(run_dir: str | Path):
    """Rebuild the actor of a run folder (or a ``checkpoint.pt`` inside one) with its weights.

    Returns:
        ``(actor, cfg)``.
    """
    from omegaconf import OmegaConf

    from firl_torchrl.recipes import graph

    path = Path(run_dir)
    folder = path.parent if path.is_file() else path
    ckpt = graph.load_checkpoint(path)
    cfg = (
        OmegaConf.create(ckpt["config"])
        if "config" in ckpt
        else OmegaConf.load(folder / "config.yaml")
    )
    probe = graph.make_env_factory(cfg, 0)()
    actor = graph.make_actor(probe, list(cfg.hidden))
    probe.close()
    actor.load_state_dict(ckpt["actor"])
    return actor, cfg


def _evaluate(actor, cfg, episodes: int, seeds: Sequence[int], deterministic: bool | str = True):
    from omegaconf import OmegaConf

    from firl_torchrl.evaluation import evaluate

    return evaluate(
        actor,
        cfg.task.id,
        episodes=episodes,
        seeds=list(seeds),
        deterministic=deterministic,
        fall_penalty=float(cfg.task.fall_penalty),
        env_kwargs=OmegaConf.to_container(cfg.task.env_kwargs, resolve=True),
        num_envs=min(int(cfg.task.eval_num_envs), episodes),
        finsler=OmegaConf.to_container(cfg.task.finsler, resolve=True),
    )


def evaluate_checkpoint(
    checkpoint: str | Path,
    episodes: int = 100,
    seeds: Sequence[int] = (0,),
    deterministic: bool | str = True,
):
    """``firl evaluate``: the :func:`~firl_torchrl.evaluation.evaluate` result of a saved run.

    Raises:
        FileNotFoundError: ``checkpoint`` does not exist or its folder holds no checkpoint.
        RecipeError: ``checkpoint`` is not a firl checkpoint.
        (Both name ``checkpoint=<the value>`` first.)
    """
    from firl_torchrl.recipes import graph
    from firl_torchrl.recipes.config import RecipeError

    try:
        graph.load_checkpoint(checkpoint)
    except (FileNotFoundError, RecipeError) as err:
        raise type(err)(f"checkpoint={checkpoint}: {err}") from None
    actor, cfg = load_actor(checkpoint)
    return _evaluate(actor, cfg, episodes, seeds, deterministic)


def rollout_paths(
    actor, cfg, episodes: int = 8, max_steps: int = 400, seed: int = 0
) -> list[torch.Tensor]:
    """Root positions ``[T_i, 3]`` of the first episode of ``episodes`` envs (deterministic)."""
    from omegaconf import OmegaConf
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from firl_torchrl import keys
    from firl_torchrl.envs import make_env

    env = make_env(
        cfg.task.id,
        num_envs=episodes,
        seed=seed,
        **OmegaConf.to_container(cfg.task.env_kwargs, resolve=True),
    )
    try:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = env.rollout(max_steps, actor, break_when_any_done=False)
    finally:
        env.close()
    pos = td["next", keys.ROOT_POS].reshape(episodes, -1, 3)
    done = td["next", "done"].reshape(episodes, -1)
    paths = []
    for i in range(episodes):
        idx = done[i].nonzero()
        end = int(idx[0]) + 1 if len(idx) else pos.shape[1]
        start = td[keys.ROOT_POS].reshape(episodes, -1, 3)[i, :1]
        paths.append(torch.cat([start, pos[i, :end]]))
    return paths


def run_one(
    task: str, method: str, seed: int, overrides: Sequence[str], out_dir: str, episodes: int
) -> dict:
    """Train one (method, seed), evaluate it and roll out a few paths (a picklable job)."""
    from firl_torchrl.recipes import compose, train

    cfg = compose(
        [
            f"method={method}",
            f"task={task}",
            f"seed={seed}",
            f"run_dir={out_dir}/runs/{method}-seed{seed}",
            "progress=false",
            *overrides,
        ]
    )
    result = train(cfg)
    evaluation = _evaluate(result.actor, cfg, episodes, [EVAL_SEED_OFFSET + seed])
    paths = rollout_paths(result.actor, cfg, seed=EVAL_SEED_OFFSET + seed)
    return {
        "method": method,
        "seed": seed,
        "eval": evaluation,
        "history": result.history,
        "paths": paths,
        "run_dir": str(result.run_dir),
    }


def _run_line(result: dict, done: int, total: int, elapsed: float) -> str:
    """One line per finished run of :func:`compare`."""
    sub = result["eval"]["deterministic"]
    return (
        f"[{done}/{total} runs, {elapsed:.0f} s] {result['method']} seed {result['seed']}: "
        f"success {float(sub['success_rate'].mean()):.3f}  "
        f"fall {float(sub['fall_rate'].mean()):.3f}  "
        f"CVaR_0.1 cost {float(sub['cvar_cost'].mean()):.3f}"
    )


def job_order(critics: Sequence[str]) -> list[int]:
    """The order in which :func:`compare` submits its jobs to the pool (``critics[i]``: the
    ``method.critic`` of job ``i``): every non-scalar critic (``nested``, ``quantile``: the
    slower updates) before the scalar ones, job order otherwise, so that the pool does not end
    on one slow job with the other workers idle. Results keep job order whatever this is.

    Examples:
        >>> job_order(["scalar", "scalar", "nested", "quantile"])
        [2, 3, 0, 1]
    """
    return sorted(range(len(critics)), key=lambda i: critics[i] == "scalar")


def _unique(values: Sequence, what: str) -> list:
    """``values`` without repeats (first occurrence kept): a method or seed named twice would
    train the same run folder twice and tabulate its row twice."""
    out = list(dict.fromkeys(values))
    if len(out) < len(values):
        import warnings

        warnings.warn(f"compare: {what} {list(values)} repeat a name; using {out}.", stacklevel=3)
    return out


def _mean_std(values: list[float]) -> tuple[float, float]:
    vals = [v for v in values if not math.isnan(v)]
    if not vals:
        return math.nan, math.nan
    m = sum(vals) / len(vals)
    sd = math.sqrt(sum((v - m) ** 2 for v in vals) / (len(vals) - 1)) if len(vals) > 1 else 0.0
    return m, sd


def summary_rows(per_seed: list[dict[str, Any]], methods: Sequence[str]) -> list[dict[str, Any]]:
    """Mean and std over seeds of the :data:`COLUMNS` metrics, one row per method.

    Examples:
        >>> rows = summary_rows([{"method": "ppo", "success_rate": 0.5}, {"method": "ppo", "success_rate": 1.0}], ["ppo"])
        >>> rows[0]["success_rate"], round(rows[0]["success_rate_std"], 3)
        (0.75, 0.354)
    """
    rows = []
    for m in dict.fromkeys(methods):  # one row per method, even if ``methods`` repeats one
        mine = [r for r in per_seed if r["method"] == m]
        row: dict[str, Any] = {"method": m, "seeds": len(mine)}
        for _, key in COLUMNS:
            if any(key in r for r in mine):
                row[key], row[f"{key}_std"] = _mean_std([float(r[key]) for r in mine if key in r])
        rows.append(row)
    return rows


def to_markdown(
    rows: list[dict[str, Any]],
    task: str,
    seeds: Sequence[int] | None = None,
    baseline: str | None = None,
) -> str:
    """The comparison table, ``mean ± std`` cells (``seeds``: named in the caption;
    ``baseline``: the method that "energy (norm.)" divides by, named under the table)."""
    head = "| method | " + " | ".join(label for label, _ in COLUMNS) + " |"
    over = f"seeds {', '.join(map(str, seeds))}" if seeds else "seeds"
    lines = [f"**{task}** (mean ± std over {over})", "", head, "|" + " --- |" * (len(COLUMNS) + 1)]
    for r in rows:
        cells = []
        for _, key in COLUMNS:
            m, sd = r.get(key, math.nan), r.get(f"{key}_std", math.nan)
            cells.append(f"{m:.3f} ± {sd:.3f}")
        lines.append(f"| {r['method']} | " + " | ".join(cells) + " |")
    if baseline:
        lines += [
            "",
            f"energy (norm.): the energy divided by {baseline}'s on the same task and seed.",
        ]
    return "\n".join(lines)


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    columns = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(
                {k: (" ".join(map(str, v)) if isinstance(v, list) else v) for k, v in r.items()}
            )


def compare(
    task: str = "DirectionalTerrain",
    methods: Sequence[str] = ("ppo", "ppo_finsler", "dist_ppo", "firl"),
    seeds: Sequence[int] = (0, 1, 2),
    episodes: int = 100,
    out_dir: str | Path | None = None,
    overrides: Sequence[str] = (),
    jobs: int = 1,
    baseline: str = "ppo",
    figures: bool = True,
    progress: bool = True,
) -> CompareResult:
    """Train and evaluate ``methods x seeds`` on ``task`` (see the module docstring).

    Every recipe is composed (and so validated) before the first run starts. ``jobs > 1``
    runs that many (method, seed) jobs in parallel processes (spawn), each with
    ``torch_threads`` threads, the non-scalar-critic methods first (longest first,
    :func:`job_order`). A method or seed named twice is run and tabulated once.
    ``progress``: a tqdm bar of runs done / total with the elapsed time, and one line per
    finished run (its evaluation's success, fall rate and CVaR_0.1 cost).

    Raises:
        RecipeError: empty ``methods`` or ``seeds``, or a recipe that :func:`train` would
            reject (checked for every method before the output folder is made).
    """
    from firl_torchrl.evaluation import comparison_table
    from firl_torchrl.recipes import compose
    from firl_torchrl.recipes.config import RecipeError, group_options
    from firl_torchrl.recipes.train import build_modules, check_config

    methods = _unique([str(m) for m in methods], "methods")
    seeds = _unique([int(s) for s in seeds], "seeds")
    if not methods:
        raise RecipeError(
            f"methods={methods} is empty; name at least one, e.g. methods=[ppo,firl] "
            f"(valid methods: {', '.join(group_options('method'))})."
        )
    if not seeds:
        raise RecipeError(f"seeds={seeds} is empty; name at least one, e.g. seeds=[0,1,2].")
    if baseline not in methods:
        baseline = methods[0]
    critic = {}
    for m in methods:  # fail on a bad method/task/override/value before any training
        cfg = compose([f"method={m}", f"task={task}", *overrides])
        check_config(cfg)
        build_modules(cfg, seeds[0])
        critic[m] = cfg.method.critic
    out = Path(out_dir or f"results/compare-{task.replace('/', '_')}")
    out.mkdir(parents=True, exist_ok=True)
    jobs_args = [(task, m, s, list(overrides), str(out), episodes) for m in methods for s in seeds]
    results: list[dict | None] = [None] * len(jobs_args)
    bar = tqdm(
        total=len(jobs_args),
        unit="run",
        desc=f"compare {task}",
        disable=not progress,
        dynamic_ncols=True,
        bar_format="{desc}: {n_fmt}/{total_fmt} runs [{elapsed} elapsed, {remaining} left]",
    )
    t0 = time.perf_counter()

    def finished(i: int, result: dict) -> None:
        results[i] = result
        bar.update(1)
        if progress:
            bar.write(_run_line(result, bar.n, len(jobs_args), time.perf_counter() - t0))

    try:
        if jobs > 1:
            order = job_order([critic[a[1]] for a in jobs_args])
            ctx = mp.get_context("spawn")
            with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
                futures = {pool.submit(run_one, *jobs_args[i]): i for i in order}
                for fut in as_completed(futures):
                    finished(futures[fut], fut.result())
        else:
            for i, a in enumerate(jobs_args):
                finished(i, run_one(*a))
    finally:
        bar.close()

    evals = {m: [r["eval"] for r in results if r["method"] == m] for m in methods}
    per_seed = comparison_table(evals, baseline=baseline, per_seed=True)
    for row in per_seed:
        row["seed"] = int(row["seed"]) - EVAL_SEED_OFFSET
    rows = summary_rows(per_seed, methods)
    md = to_markdown(rows, task, seeds, baseline)
    files = [out / "comparison.md", out / "comparison.csv", out / "runs.csv"]
    files[0].write_text(md + "\n", encoding="utf-8")
    _write_csv(files[1], rows)
    _write_csv(files[2], per_seed)
    histories = {m: [r["history"] for r in results if r["method"] == m] for m in methods}
    if figures:
        from firl_torchrl import plots

        paths = {m: {r["seed"]: r["paths"] for r in results if r["method"] == m} for m in methods}
        files.append(plots.pareto(per_seed, out / "pareto.png", title=task, baseline=baseline))
        files.append(plots.learning_curves(histories, out / "learning_curves.png", title=task))
        files.append(plots.trajectories(paths, out / "trajectories.png", task=task))
    return CompareResult(rows, per_seed, md, files, histories)
