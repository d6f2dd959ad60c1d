r"""``compare``: train several methods x seeds on one task, evaluate, tabulate and plot.

For every (method, seed): ``train(compose([method=..., task=..., seed=...] + overrides))``,
then :func:`firl_torchrl.evaluation.evaluate` of the trained actor (deterministic mode,
``episodes`` episodes, evaluation seed ``10_000 + seed`` shared by all methods: common
random numbers), with the task's Finsler weights and fall penalty for every method.

The table (:func:`summary_rows`, :func:`to_markdown`), one row per method:

* **success, fall**: the rate over the pooled episodes of the method's seeds (``S x
  episodes``) with its Wilson 95% interval (:func:`~firl_torchrl.evaluation.wilson_interval`);
* **CVaR_0.1 cost**: the CVaR_0.1 of the pooled episode costs with its percentile-bootstrap
  95% interval over episodes (:func:`~firl_torchrl.evaluation.bootstrap_cvar_interval`);
* **energy (norm.)** (energy divided by the baseline method's on the same seed),
  **energy/m**, **CVaR_0.1 impact**: mean ± std over the seeds;
* **reaches the goal**: ``k of n`` training seeds whose success rate is at least
  :data:`REACH_MIN` (a seed below it stood still or failed: a trap, counted, not averaged);
* on a terrain task (an env with a :class:`~firl_torchrl.exact.terrain_lattice.TerrainLayout`),
  **slip-region paths**: how many of :data:`PATH_EPISODES` deterministic paths per seed
  (pooled) enter the slip region, classified the lattice's way
  (:func:`classify_paths`); ``runs.csv`` has the per-seed counts.

The intervals are over evaluation episodes given the trained policies; the spread between
training seeds is what the ± std columns show. The per-seed mean ± std of every column stays
in ``comparison.csv`` (``<metric>``, ``<metric>_std``; the pooled values are
``<metric>_pooled``, ``<metric>_ci_low``, ``<metric>_ci_high``), the per-seed values in
``runs.csv``. Figures (:mod:`firl_torchrl.plots`): ``pareto.png`` (with the intervals as error
bars), ``learning_curves.png``, ``trajectories.png`` (on a terrain task, over the terrain
with its four exact optima, :func:`exact_paths`).
"""

from __future__ import annotations

import csv
import math
import multiprocessing as mp
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

__all__ = [
    "CompareResult",
    "EVAL_SEED_OFFSET",
    "default_eval_seeds",
    "compare",
    "evaluate_checkpoint",
    "classify_paths",
    "exact_paths",
    "job_order",
    "load_actor",
    "pooled_intervals",
    "record_video",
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
#: the columns shown pooled over the seeds' episodes with a 95% interval (Wilson for the
#: rates, percentile bootstrap over episodes for the CVaR); the others: mean ± std over seeds
POOLED = ("success_rate", "fall_rate", "cvar_cost")
#: coverage of the table's intervals
CONFIDENCE = 0.95
#: a training seed "reaches the goal" if it succeeds in at least this share of its episodes
REACH_MIN = 0.05
#: deterministic paths per run that a terrain task classifies (:func:`classify_paths`)
PATH_EPISODES = 100
#: of those, the paths per run the trajectories figure draws
FIGURE_PATHS = 8


@dataclass
class CompareResult:
    """Rows (:func:`summary_rows`), per-seed rows, the Markdown table and written files."""

    rows: list[dict[str, Any]]
    per_seed: list[dict[str, Any]]
    markdown: str
    files: list[Path] = field(default_factory=list)
    histories: dict[str, list[list[dict[str, float]]]] = field(default_factory=dict)


def load_actor(run_dir: str | Path):
    """Rebuild the policy of a run folder (or a ``checkpoint.pt`` inside one) with its weights:
    the actor, behind the run's frozen observation normalisation when it trained with
    ``task.obs_norm`` (:func:`~firl_torchrl.recipes.graph.normalized_policy`), so it reads the
    raw observations of ``make_env``.

    Returns:
        ``(policy, cfg)``.
    """
    from omegaconf import OmegaConf

    from firl_torchrl.recipes import graph
    from firl_torchrl.recipes.checkpoint import load_checkpoint

    path = Path(run_dir)
    folder = path.parent if path.is_file() else path
    ckpt = load_checkpoint(path)
    cfg = (
        OmegaConf.create(ckpt["config"])
        if "config" in ckpt
        else OmegaConf.load(folder / "config.yaml")
    )
    probe = graph.make_env_factory(cfg, 0)()
    actor = graph.make_actor(probe, list(cfg.hidden))
    probe.close()
    actor.load_state_dict(ckpt["actor"])
    return graph.normalized_policy(actor, ckpt.get("obs_norm")), cfg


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


def default_eval_seeds(cfg) -> list[int]:
    """The evaluation seeds of a run trained with ``cfg``: ``[EVAL_SEED_OFFSET + cfg.seed]``,
    the seeds :func:`compare` evaluates it on (so ``firl evaluate`` of a compare run
    reproduces its row of the table)."""
    return [EVAL_SEED_OFFSET + int(cfg.seed)]


def evaluate_checkpoint(
    checkpoint: str | Path,
    episodes: int = 100,
    seeds: Sequence[int] | None = None,
    deterministic: bool | str = True,
):
    """``firl evaluate``: the :func:`~firl_torchrl.evaluation.evaluate` result of a saved run.

    ``seeds``: the evaluation seeds; ``None`` (the default) evaluates on
    :func:`default_eval_seeds`, ``10000 + the run's training seed``, as :func:`compare` does,
    so the same checkpoint gives the numbers of the comparison table.

    Raises:
        FileNotFoundError: ``checkpoint`` does not exist or its folder holds no checkpoint.
        RecipeError: ``checkpoint`` is not a firl checkpoint.
        (Both name ``checkpoint=<the value>`` first.)
    """
    from firl_torchrl.recipes.checkpoint import load_checkpoint
    from firl_torchrl.recipes.config import RecipeError

    try:
        load_checkpoint(checkpoint)
    except (FileNotFoundError, RecipeError) as err:
        raise type(err)(f"checkpoint={checkpoint}: {err}") from None
    actor, cfg = load_actor(checkpoint)
    seeds = default_eval_seeds(cfg) if seeds is None else list(seeds)
    return _evaluate(actor, cfg, episodes, seeds, deterministic)


#: frames kept by a MuJoCo video: every ``VIDEO_SKIP``-th step (real time at 1 / (skip dt))
VIDEO_SKIP = 4


def record_video(
    checkpoint: str | Path,
    path: str | Path,
    seed: int | None = None,
    width: int = 320,
    height: int = 240,
    max_steps: int = 2000,
) -> Path:
    """``firl evaluate ... video=<path>``: what a saved run's deterministic policy does.

    MuJoCo and Spot tasks: one episode on the evaluation seed (default: the run's
    :func:`default_eval_seeds`, the first episode ``firl evaluate`` scores), rendered off
    screen by :class:`~firl_torchrl.envs.render.MujocoPixels` and recorded by TorchRL's
    :class:`~torchrl.record.VideoRecorder` (every :data:`VIDEO_SKIP`-th step, through a
    ``CSVLogger``), written as an animated GIF at real-time speed (``path`` ending ``.gif``)
    or a strip of six frames (``.png``). DirectionalTerrain tasks: the trajectory figure of
    the deterministic paths over the terrain (``.png``).

    Raises:
        ValueError: ``path`` ends neither in ``.gif`` nor ``.png`` (or a DirectionalTerrain
            task with ``.gif``).
    """
    import tempfile

    from omegaconf import OmegaConf
    from torchrl.envs.utils import ExplorationType, set_exploration_type
    from torchrl.record import VideoRecorder
    from torchrl.record.loggers.csv import CSVLogger

    from firl_torchrl.envs import make_env
    from firl_torchrl.envs.render import MujocoPixels, frame_strip, write_gif
    from firl_torchrl.transforms.energy import env_dt

    path = Path(path)
    if path.suffix not in (".gif", ".png"):
        raise ValueError(
            f"video={path}: give a .gif (an animation) or a .png (a strip of frames; the "
            "trajectory figure on DirectionalTerrain)."
        )
    actor, cfg = load_actor(checkpoint)
    seed = default_eval_seeds(cfg)[0] if seed is None else int(seed)
    if str(cfg.task.id).startswith("DirectionalTerrain"):
        if path.suffix != ".png":
            raise ValueError(
                f"video={path}: DirectionalTerrain is drawn as its trajectory figure; give a .png."
            )
        from firl_torchrl.plots import trajectories

        paths = rollout_paths(actor, cfg, episodes=FIGURE_PATHS, max_steps=600, seed=seed)
        return trajectories(
            {cfg.method.name: {int(cfg.seed): paths}},
            path,
            task=cfg.task.id,
            terrain=task_terrain(cfg),
        )
    kwargs = OmegaConf.to_container(cfg.task.env_kwargs, resolve=True)
    env = make_env(cfg.task.id, num_envs=1, seed=seed, **kwargs)
    with tempfile.TemporaryDirectory() as tmp:
        logger = CSVLogger(exp_name="video", log_dir=tmp, video_format="pt")
        recorder = VideoRecorder(logger, tag="episode", skip=VIDEO_SKIP, make_grid=False)
        env.append_transform(MujocoPixels(cfg.task.id, width, height))
        env.append_transform(recorder)
        try:
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                env.rollout(max_steps, actor)  # (stops at the episode's end)
            recorder.dump()
            (saved,) = Path(tmp).rglob("*.pt")
            video = torch.load(saved, weights_only=True)
            fps = 1.0 / (VIDEO_SKIP * env_dt(env))
        finally:
            env.close()
    if path.suffix == ".gif":
        return write_gif(video, path, fps=fps)
    n = video.shape[1]
    steps = torch.linspace(0, n - 1, min(6, n)).round().int().tolist()
    labels = [f"t = {k / fps:.1f} s" for k in steps]
    return frame_strip(video, path, count=6, labels=labels)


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
    evaluation = _evaluate(result.policy, cfg, episodes, [EVAL_SEED_OFFSET + seed])
    terrain = task_terrain(cfg)
    n_paths = PATH_EPISODES if terrain is not None else FIGURE_PATHS
    paths = rollout_paths(
        result.policy, cfg, episodes=n_paths, max_steps=600, seed=EVAL_SEED_OFFSET + seed
    )
    return {
        "method": method,
        "seed": seed,
        "eval": evaluation,
        "history": result.history,
        "paths": paths[:FIGURE_PATHS],
        "path_counts": classify_paths(paths, terrain) if terrain is not None else {},
        "run_dir": str(result.run_dir),
    }


def classify_paths(paths: Sequence[torch.Tensor], terrain: Any) -> dict[str, int]:
    """Count the deterministic root paths ``[T, 3]`` that enter the slip region and that
    reach the goal, the lattice's way.

    A path enters the slip region if any of its segments has friction-ellipse use ``u >= 1``
    (:meth:`~firl_torchrl.exact.terrain_lattice.TerrainLayout.path_utilisation`, the lattice's
    ``enters_slip_region``: the exact task-reward optimum's "Blind Ascent" does, the shaped
    optima do not, docs/terrain_exact.md); it reaches the goal if its last point lies within
    ``goal_radius + 0.3`` m of the goal (the last recorded step is inside the disc).

    Returns:
        ``{"paths": n, "slip_paths": k, "goal_paths": j}``.

    Examples:
        >>> import torch
        >>> from firl_torchrl.exact.terrain_lattice import TerrainLayout
        >>> y = torch.linspace(0, 10, 41)
        >>> up = torch.stack((torch.zeros(41), y, torch.zeros(41)), -1)  # the fall line
        >>> classify_paths([up, up[:2]], TerrainLayout())
        {'paths': 2, 'slip_paths': 1, 'goal_paths': 1}
    """
    gx, gy = terrain.goal
    slip = goal = 0
    for p in paths:
        xy = p[:, :2].double()
        slip += bool((terrain.path_utilisation(xy) >= 1.0).any())
        goal += bool(
            math.hypot(float(xy[-1, 0]) - gx, float(xy[-1, 1]) - gy) < terrain.goal_radius + 0.3
        )
    return {"paths": len(paths), "slip_paths": slip, "goal_paths": goal}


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


def pooled_intervals(
    results: Sequence[Mapping[str, Any]],
    methods: Sequence[str],
    mode: str = "deterministic",
    alpha: float = 0.1,
    confidence: float = CONFIDENCE,
) -> dict[str, dict[str, float | int]]:
    """The :data:`POOLED` metrics of every method over the pooled episodes of its seeds.

    Args:
        results: :func:`run_one` results (``result["eval"][mode, "episodes"]``: ``[S, E]``
            episodes with ``success``, ``fall`` and ``cost``).
        methods: the methods to pool (one entry each).
        mode: the evaluation mode.
        alpha: the CVaR level of the cost.
        confidence: the intervals' coverage.

    Returns:
        ``{method: episode_intervals(...)}``: ``episodes``, ``success_rate``,
        ``success_rate_ci_low``, ``success_rate_ci_high``, likewise ``fall_rate`` and
        ``cvar_cost`` (:func:`~firl_torchrl.evaluation.episode_intervals`; the bootstrap is
        seeded, so the table is reproducible).
    """
    from firl_torchrl.evaluation import episode_intervals

    out = {}
    for m in dict.fromkeys(methods):
        eps = [r["eval"][mode, "episodes"] for r in results if r["method"] == m]
        if eps:
            out[m] = episode_intervals(torch.cat(eps, 0), alpha=alpha, confidence=confidence)
    return out


def summary_rows(
    per_seed: list[dict[str, Any]],
    methods: Sequence[str],
    pooled: Mapping[str, Mapping[str, float | int]] | None = None,
) -> list[dict[str, Any]]:
    """One row per method: mean and std over seeds of the :data:`COLUMNS` metrics, and, for
    the methods in ``pooled`` (:func:`pooled_intervals`), the :data:`POOLED` metrics over the
    pooled episodes with their intervals.

    Row keys: ``method``, ``seeds`` (how many), ``<metric>`` / ``<metric>_std`` (mean / std
    over seeds), ``seeds_reaching`` (the seeds with a success rate >= :data:`REACH_MIN`),
    ``paths`` / ``slip_paths`` / ``goal_paths`` (summed over the seeds, where every per-seed
    row has them: :func:`classify_paths`) and with ``pooled``: ``episodes``,
    ``<metric>_pooled``, ``<metric>_ci_low``, ``<metric>_ci_high``.

    Examples:
        >>> rows = summary_rows([{"method": "ppo", "success_rate": 0.5}, {"method": "ppo", "success_rate": 1.0}], ["ppo"])
        >>> rows[0]["success_rate"], round(rows[0]["success_rate_std"], 3), rows[0]["seeds_reaching"]
        (0.75, 0.354, 2)
        >>> pooled = {"ppo": {"episodes": 200, "success_rate": 0.75, "success_rate_ci_low": 0.69,
        ...                   "success_rate_ci_high": 0.80}}
        >>> row = summary_rows([{"method": "ppo", "success_rate": 0.5}], ["ppo"], pooled)[0]
        >>> row["episodes"], row["success_rate_pooled"], row["success_rate_ci_low"]
        (200, 0.75, 0.69)
    """
    rows = []
    for m in dict.fromkeys(methods):  # one row per method, even if ``methods`` repeats one
        mine = [r for r in per_seed if r["method"] == m]
        row: dict[str, Any] = {"method": m, "seeds": len(mine)}
        for _, key in COLUMNS:
            if any(key in r for r in mine):
                vals = [float(r[key]) for r in mine if key in r]
                row[key], row[f"{key}_std"] = _mean_std(vals)
                row[f"{key}_n"] = sum(not math.isnan(v) for v in vals)
        rates = [float(r["success_rate"]) for r in mine if "success_rate" in r]
        if rates:
            row["seeds_reaching"] = sum(v >= REACH_MIN for v in rates)
        for key in ("paths", "slip_paths", "goal_paths"):
            if mine and all(key in r for r in mine):
                row[key] = sum(int(r[key]) for r in mine)
        mp = (pooled or {}).get(m)
        if mp:
            row["episodes"] = int(mp["episodes"])
            for key in POOLED:
                if key in mp:
                    row[f"{key}_pooled"] = float(mp[key])
                    row[f"{key}_ci_low"] = float(mp[f"{key}_ci_low"])
                    row[f"{key}_ci_high"] = float(mp[f"{key}_ci_high"])
        rows.append(row)
    return rows


def _cell(row: Mapping[str, Any], key: str) -> str:
    """``pooled [low, high]`` for a :data:`POOLED` metric the row has, else ``mean ± std``."""
    if f"{key}_pooled" in row:
        return (
            f"{row[f'{key}_pooled']:.3f} [{row[f'{key}_ci_low']:.3f}, {row[f'{key}_ci_high']:.3f}]"
        )
    mean = row.get(key, math.nan)
    if math.isnan(mean):  # undefined on every seed (energy/m without forward progress)
        return UNDEFINED
    cell = f"{mean:.3f} ± {row.get(f'{key}_std', math.nan):.3f}"
    n, seeds = row.get(f"{key}_n"), row.get("seeds")
    if n is not None and seeds is not None and 0 < n < seeds:  # NaN seeds left out: say so
        cell += f" ({n} of {_seeds(seeds)})"
    return cell


#: a mean ± std cell that no seed defines (energy/m of runs that made no forward progress)
UNDEFINED = "n/a"


def _seeds(n: int) -> str:
    """``"1 seed"``, ``"3 seeds"``."""
    return f"{n} seed" if n == 1 else f"{n} seeds"


def _caption(rows: Sequence[Mapping[str, Any]], task: str, seeds: Sequence[int] | None) -> str:
    over = f"seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))}" if seeds else "seeds"
    pooled = [k for k in POOLED if any(f"{k}_pooled" in r for r in rows)]
    if not pooled:
        return f"**{task}** (mean ± std over {over})"
    counts = sorted({int(r["episodes"]) for r in rows if "episodes" in r})
    n = f"the {counts[0]:,} episodes" if len(counts) == 1 else "the episodes"
    labels = dict((k, label) for label, k in COLUMNS)
    pct = f"{CONFIDENCE:.0%}"
    parts = []
    rates = [labels[k] for k in pooled if k != "cvar_cost"]
    if rates:
        parts.append(f"{', '.join(rates)}: rate over {n} of {over} pooled, [Wilson {pct} interval]")
    if "cvar_cost" in pooled:
        parts.append(
            f"{labels['cvar_cost']}: of the pooled episode costs, [percentile bootstrap {pct} "
            "interval over episodes]"
        )
    rest = [label for label, k in COLUMNS if k not in pooled]
    if rest:
        parts.append(f"{', '.join(rest)}: mean ± std over {over}")
    return (
        f"**{task}**: {'; '.join(parts)}. The intervals are over evaluation episodes of the "
        "trained policies; the spread between training seeds is the ± std columns "
        "(comparison.csv: every column's mean ± std over seeds; runs.csv: per seed)."
    )


def to_markdown(
    rows: list[dict[str, Any]],
    task: str,
    seeds: Sequence[int] | None = None,
    baseline: str | None = None,
) -> str:
    """The comparison table: ``pooled [low, high]`` cells for the :data:`POOLED` metrics of
    rows that carry them (:func:`summary_rows` with ``pooled``), ``mean ± std`` otherwise; the
    caption says what each cell is (``seeds``: named in it; ``baseline``: the method that
    "energy (norm.)" divides by, named under the table).

    Examples:
        >>> row = {"method": "ppo", "episodes": 3000, "success_rate_pooled": 0.9167,
        ...        "success_rate_ci_low": 0.9064, "success_rate_ci_high": 0.9259,
        ...        "energy_norm": 1.0, "energy_norm_std": 0.0}
        >>> md = to_markdown([row], "T", seeds=[0, 1, 2])
        >>> row = next(ln for ln in md.splitlines() if ln.startswith("| ppo"))
        >>> row.split(" | ")[1:4:2]  # success, energy (norm.)
        ['0.917 [0.906, 0.926]', '1.000 ± 0.000']
        >>> md.splitlines()[0][:74]
        '**T**: success: rate over the 3,000 episodes of seeds 0, 1, 2 pooled, [Wil'
    """
    labels = [label for label, _ in COLUMNS]
    reach = any("seeds_reaching" in r for r in rows)
    slip = any("slip_paths" in r for r in rows)
    labels += ["reaches the goal"] * reach + ["slip-region paths"] * slip
    head = "| method | " + " | ".join(labels) + " |"
    lines = [_caption(rows, task, seeds), "", head, "|" + " --- |" * (len(labels) + 1)]
    for r in rows:
        cells = [_cell(r, key) for _, key in COLUMNS]
        if reach:
            cells.append(
                f"{r['seeds_reaching']} of {_seeds(r['seeds'])}" if "seeds_reaching" in r else "-"
            )
        if slip:
            cells.append(f"{r['slip_paths']} of {r['paths']}" if "slip_paths" in r else "-")
        lines.append(f"| {r['method']} | " + " | ".join(cells) + " |")
    notes = []
    if any(UNDEFINED in line.split(" | ") for line in lines[4:]):
        notes.append(
            f"{UNDEFINED}: undefined on every seed (energy/m: no forward progress along the "
            "slope, so no energy per metre)."
        )
    notes.append(
        "energy: the actuators' work per episode, the sum of |force x velocity| x dt, in "
        "joules; energy/m: joules per metre travelled along the slope."
    )
    if baseline:
        notes.append(
            f"energy (norm.): the energy divided by {baseline}'s on the same task and seed."
        )
    if reach:
        notes.append(
            f"reaches the goal: the training seeds that succeed in at least {REACH_MIN:.0%} of "
            "their episodes."
        )
    if slip:
        notes.append(
            f"slip-region paths: of {PATH_EPISODES} deterministic paths per seed, pooled, those "
            "that enter the slip region (u >= 1, the lattice's classifier)."
        )
    if notes:
        lines += ["", *notes]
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


def exact_paths(layout) -> dict[str, torch.Tensor]:
    """The plan-view paths ``[K, 2]`` (m) of the four exact optima on ``layout``'s lattice.

    (a) task reward, mean (PPO's objective); (b) shaped, mean (PPO+Finsler); (c) task,
    nested CVaR_0.1 (dist_ppo); (d) shaped, nested CVaR_0.1 (FiRL): each solved exactly
    (:func:`~firl_torchrl.exact.terrain_lattice.solve_terrain` on
    :func:`~firl_torchrl.exact.terrain_lattice.terrain_lattice`, the objectives
    :data:`~firl_torchrl.exact.terrain_lattice.OBJECTIVES`; about a second in all), keyed by
    :data:`firl_torchrl.plots.EXACT_LABELS` (what :func:`firl_torchrl.plots.trajectories`
    draws).
    """
    from firl_torchrl.exact.terrain_lattice import (
        OBJECTIVES,
        path_report,
        solve_terrain,
        terrain_lattice,
    )
    from firl_torchrl.plots import EXACT_LABELS

    mdps = {
        kind: terrain_lattice(layout, kind)
        for kind in dict.fromkeys(k for k, _ in OBJECTIVES.values())
    }
    out = {}
    for tag, (kind, alpha) in OBJECTIVES.items():
        mdp = mdps[kind]
        report = path_report(mdp, solve_terrain(mdp, alpha).policy)
        out[EXACT_LABELS.get(tag, tag)] = mdp.info["xy"][report["cells"]]
    return out


def task_terrain(cfg) -> Any:
    """The :class:`~firl_torchrl.exact.terrain_lattice.TerrainLayout` of ``cfg``'s task env
    (its base env's ``terrain`` attribute, ``task.env_kwargs`` applied), or ``None`` when the
    env has none: decided by the env, not by the task id."""
    from omegaconf import OmegaConf

    from firl_torchrl.envs import make_env
    from firl_torchrl.exact.terrain_lattice import TerrainLayout

    env = make_env(
        cfg.task.id, num_envs=1, **OmegaConf.to_container(cfg.task.env_kwargs, resolve=True)
    )
    try:
        base = env
        while hasattr(base, "base_env"):
            base = base.base_env
        terrain = getattr(base, "terrain", None)
    finally:
        env.close()
    return terrain if isinstance(terrain, TerrainLayout) else None


def make_out_dir(path: str | Path) -> Path:
    """``out=``'s folder, made before anything is trained.

    Raises:
        RecipeError: it cannot be made (one line naming ``out=`` and the reason).
    """
    from firl_torchrl.recipes.config import RecipeError

    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RecipeError(
            f"out={path}: cannot create the output folder ({err.strerror or err}); choose a "
            "writable folder."
        ) from None
    return out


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
    out = make_out_dir(out_dir or f"results/compare-{task.replace('/', '_')}")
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
    counts = {(r["method"], r["seed"]): r.get("path_counts", {}) for r in results}
    for row in per_seed:
        row["seed"] = int(row["seed"]) - EVAL_SEED_OFFSET
        row.update(counts.get((row["method"], row["seed"]), {}))
    rows = summary_rows(per_seed, methods, pooled_intervals(results, methods))
    md = to_markdown(rows, task, seeds, baseline)
    files = [out / "comparison.md", out / "comparison.csv", out / "runs.csv"]
    files[0].write_text(md + "\n", encoding="utf-8")
    _write_csv(files[1], rows)
    _write_csv(files[2], per_seed)
    histories = {m: [r["history"] for r in results if r["method"] == m] for m in methods}
    if figures:
        from firl_torchrl import plots

        terrain = task_terrain(cfg)
        exact = exact_paths(terrain) if terrain is not None else None
        paths = {m: {r["seed"]: r["paths"] for r in results if r["method"] == m} for m in methods}
        files.append(
            plots.pareto(per_seed, out / "pareto.png", title=task, baseline=baseline, summary=rows)
        )
        files.append(plots.learning_curves(histories, out / "learning_curves.png", title=task))
        files.append(
            plots.trajectories(
                paths, out / "trajectories.png", task=task, terrain=terrain, exact=exact
            )
        )
    return CompareResult(rows, per_seed, md, files, histories)
