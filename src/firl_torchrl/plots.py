"""Figures of the comparisons (matplotlib, Agg backend, PNG).

* :func:`pareto`: the energy-risk scatter (energy divided by the baseline method's on the
  same task and seed vs CVaR_0.1 episode cost), one small dot per (method, seed) and a
  diamond at the mean over seeds, both named in the legend;
* :func:`learning_curves`: training success rate and CVaR_0.1 of the episode cost against
  frames (line: mean over seeds, band: min/max over seeds, both named in the legend);
* :func:`trajectories`: deterministic paths of each method over the terrain, every seed (one
  line style per seed, named in the title); plan view with the slip zone and the steep band
  for DirectionalTerrain, x-z profile otherwise; the limits follow the data;
* :func:`robustness`: success and CVaR_0.1 against slope angle (``firl sweep-slope``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["pareto", "learning_curves", "trajectories", "robustness"]


def _colors(methods: Sequence[str]) -> dict[str, Any]:
    cmap = plt.get_cmap("tab10")
    return {m: cmap(i % 10) for i, m in enumerate(methods)}


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def pareto(
    rows: Sequence[Mapping[str, Any]], path: str | Path, title: str = "", baseline: str = "ppo"
) -> Path:
    """Energy (divided by ``baseline``'s on the same task and seed) against CVaR_0.1 cost.

    Small dots: one per (method, seed); diamonds: the mean over seeds.

    Examples:
        >>> import tempfile, os
        >>> rows = [{"method": "ppo", "energy_norm": 1.0, "cvar_cost": 3.0},
        ...         {"method": "firl", "energy_norm": 0.9, "cvar_cost": 2.0}]
        >>> p = pareto(rows, os.path.join(tempfile.mkdtemp(), "p.png"))
        >>> p.stat().st_size > 0
        True
    """
    methods = list(dict.fromkeys(r["method"] for r in rows))
    colors = _colors(methods)
    fig, ax = plt.subplots(figsize=(5, 4))
    for m in methods:
        pts = [(r["energy_norm"], r["cvar_cost"]) for r in rows if r["method"] == m]
        xs, ys = zip(*pts)
        ax.scatter(xs, ys, color=colors[m], alpha=0.4, s=20)
        ax.scatter(  # the mean over seeds
            [sum(xs) / len(xs)],
            [sum(ys) / len(ys)],
            color=colors[m],
            s=90,
            marker="D",
            edgecolor="black",
            label=m,
        )
    ax.scatter([], [], color="gray", alpha=0.4, s=20, label="one seed")
    ax.scatter([], [], color="gray", s=90, marker="D", edgecolor="black", label="mean over seeds")
    ax.set_xlabel(f"energy / {baseline}'s energy (same task and seed)")
    ax.set_ylabel("CVaR$_{0.1}$ episode cost (lower is safer)")
    ax.set_title(title or "energy-risk trade-off")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def learning_curves(
    histories: Mapping[str, Sequence[Sequence[Mapping[str, float]]]],
    path: str | Path,
    title: str = "",
) -> Path:
    """Training success rate and CVaR_0.1 episode cost against frames, per method.

    Line: the mean over seeds; band: the min/max over seeds (both in the legend).
    """
    colors = _colors(list(histories))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, key, label in (
        (axes[0], "train/success_rate", "success rate (last 200 episodes)"),
        (axes[1], "train/episode_cost_cvar0.1", "CVaR$_{0.1}$ episode cost"),
    ):
        for m, runs in histories.items():
            curves = [[(h["frames"], h[key]) for h in run if key in h] for run in runs]
            curves = [c for c in curves if c]
            if not curves:
                continue
            n = min(len(c) for c in curves)
            xs = [curves[0][i][0] for i in range(n)]
            vals = [[c[i][1] for c in curves] for i in range(n)]
            mean = [sum(v) / len(v) for v in vals]
            ax.plot(xs, mean, color=colors[m], label=f"{m} (mean of {len(curves)} seeds)")
            ax.fill_between(
                xs, [min(v) for v in vals], [max(v) for v in vals], color=colors[m], alpha=0.15
            )
        ax.set_xlabel("frames")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    from matplotlib.patches import Patch

    handles, labels = axes[0].get_legend_handles_labels()
    handles.append(Patch(color="gray", alpha=0.15))
    labels.append("band: min/max over seeds")
    axes[0].legend(handles, labels, fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def trajectories(
    paths: Mapping[str, Sequence[Any] | Mapping[int, Sequence[Any]]],
    path: str | Path,
    task: str = "",
) -> Path:
    """Deterministic root paths ``[T, 3]`` of each method over the terrain, every seed.

    ``paths[method]`` is ``{seed: [paths]}`` (one line style per seed, the seeds named in
    the title) or a plain list of paths. The axis limits cover every path and the scene.

    Examples:
        >>> import tempfile, os, torch
        >>> p = torch.tensor([[0.0, 0.0, 0.0], [10.0, 1.0, 0.0]])
        >>> out = trajectories({"ppo": {0: [p], 1: [p]}}, os.path.join(tempfile.mkdtemp(), "t.png"),
        ...                    task="DirectionalTerrain")
        >>> out.stat().st_size > 0
        True
    """
    colors = _colors(list(paths))
    by_seed = {
        m: dict(ps) if isinstance(ps, Mapping) else {None: list(ps)} for m, ps in paths.items()
    }
    seeds = list(dict.fromkeys(s for d in by_seed.values() for s in d if s is not None))
    styles = {s: ("-", "--", ":", "-.")[i % 4] for i, s in enumerate(seeds)}
    fig, ax = plt.subplots(figsize=(7, 3.8))
    plan = str(task).startswith("DirectionalTerrain")
    xs, ys = [], []
    if plan:
        from matplotlib.patches import Circle

        ax.add_patch(Circle((4.0, 0.0), 1.0, color="red", alpha=0.15, label="slip zone"))
        ax.axhspan(1.2, 3.0, color="gray", alpha=0.15, label="steep band (26 deg)")
        ax.plot([0], [0], "ko")
        ax.plot([8], [0], "k*", markersize=12, label="goal")
        xs += [-0.5, 9.0]  # start, zone and goal always in view
        ys += [-1.5, 3.0]
        ax.set_xlabel("x across the 12 deg slope (m)")
        ax.set_ylabel("y uphill (m)")
    else:
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
    for m, per_seed in by_seed.items():
        first = True
        for s, ps in per_seed.items():
            for p in ps:
                p = p.detach().cpu().numpy() if hasattr(p, "detach") else p
                x, y = p[:, 0], (p[:, 1] if plan else p[:, 2])
                xs += [float(x.min()), float(x.max())]
                ys += [float(y.min()), float(y.max())]
                ax.plot(
                    x,
                    y,
                    color=colors[m],
                    ls=styles.get(s, "-"),
                    alpha=0.7,
                    lw=1.2,
                    label=m if first else None,
                )
                first = False
    for s in seeds:  # the line style of each seed
        ax.plot([], [], color="gray", ls=styles[s], label=f"seed {s}")
    if xs:
        pad_x = 0.05 * (max(xs) - min(xs)) or 0.5
        pad_y = 0.05 * (max(ys) - min(ys)) or 0.5
        ax.set_xlim(min(xs) - pad_x, max(xs) + pad_x)
        ax.set_ylim(min(ys) - pad_y, max(ys) + pad_y)
    which = f"seeds {', '.join(map(str, seeds))}" if seeds else "all runs"
    ax.set_title(f"{task}: deterministic paths, {which}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best", ncol=2)
    if plan:
        ax.set_aspect("equal", adjustable="box")  # keeps the limits, shrinks the box
    return _save(fig, path)


def robustness(rows: Sequence[Mapping[str, Any]], path: str | Path, title: str = "") -> Path:
    """Success rate and CVaR_0.1 episode cost against slope angle, per method."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    colors = _colors(methods)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, key, label in (
        (axes[0], "success_rate", "success rate"),
        (axes[1], "cvar_cost", "CVaR$_{0.1}$ cost"),
    ):
        for m in methods:
            pts = sorted(
                (r["slope_deg"], r[key], r.get(f"{key}_std", 0.0)) for r in rows if r["method"] == m
            )
            xs, ys, sd = zip(*pts)
            sd = [0.0 if (s is None or math.isnan(s)) else s for s in sd]
            ax.errorbar(xs, ys, yerr=sd, color=colors[m], marker="o", capsize=3, label=m)
        ax.set_xlabel("slope (deg)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title or "robustness to slope")
    return _save(fig, path)
