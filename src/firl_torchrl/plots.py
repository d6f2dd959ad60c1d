"""Figures of the comparisons (matplotlib, Agg backend, PNG).

* :func:`pareto`: the energy-risk scatter (energy divided by the baseline method's on the
  same task and seed vs CVaR_0.1 episode cost), one small dot per (method, seed) and a
  diamond per method: at the mean over seeds, or (``summary=``, what ``compare`` draws) at
  the pooled CVaR_0.1 with error bars (vertical: its bootstrap 95% interval over episodes;
  horizontal: the std of the energy over seeds), all named in the legend;
* :func:`learning_curves`: training success rate and CVaR_0.1 of the episode cost against
  frames (line: mean over seeds, band: min/max over seeds, both named in the legend);
* :func:`trajectories`: deterministic paths of each method over the terrain, every seed (one
  line style per seed, named in the title); given a ``terrain``
  (:class:`~firl_torchrl.exact.terrain_lattice.TerrainLayout`) a plan view over its height
  contours, slip region and goal (:func:`draw_terrain`) with the exact optima beneath the
  learned paths (:func:`draw_exact_paths`); without one, the plan view with the slip disc
  and steep band of the contour layout (``DirectionalTerrain-contour``) for DirectionalTerrain
  ids, x-z profile otherwise;
  the limits follow the data;
* :func:`draw_terrain`, :func:`draw_exact_paths`: the terrain and exact-path drawing shared
  with ``studies/terrain_exact.py`` (docs/img/terrain_exact.png);
* :func:`robustness`: success and CVaR_0.1 against slope angle (``firl sweep-slope``): the
  pooled rate with its Wilson interval and the pooled CVaR with its bootstrap interval, as the
  tables (a rate's bar never leaves [0, 1]).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = [
    "EXACT_LABELS",
    "draw_exact_paths",
    "draw_terrain",
    "learning_curves",
    "pareto",
    "robustness",
    "trajectories",
]

#: the four exact optima of a terrain layout (``terrain_lattice.OBJECTIVES`` tags)
EXACT_LABELS = {
    "a": "(a) task, mean (PPO)",
    "b": "(b) shaped, mean (PPO+Finsler)",
    "c": "(c) task, nested CVaR_0.1 (dist_ppo)",
    "d": "(d) shaped, nested CVaR_0.1 (FiRL)",
}
#: their colours (the learned paths take tab10's first colours; these avoid them)
EXACT_COLORS = ("black", "tab:pink", "tab:olive", "tab:cyan")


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


def draw_terrain(ax, terrain, *, shade: bool = True, legend: bool = False, levels: int = 20):
    """Draw a :class:`~firl_torchrl.exact.terrain_lattice.TerrainLayout` in plan view on ``ax``.

    Over the layout's grid (``x_range x y_range``): the worst-heading slip rate as red
    shading (``shade``), its half-maximum contour (the ``u = 1`` line: the slip region's
    edge) in dark red, ``levels`` labelled height contours (m), the start (black dot) and
    the goal disc (gold); equal aspect, axis labels. ``legend``: proxy entries for the slip
    line, start and goal. The one drawing of the seeds' terrain
    (``studies/terrain_exact.py`` and :func:`trajectories`).

    Returns:
        The shading's ``QuadMesh`` (for a colour bar), or ``None`` without ``shade``.

    Examples:
        >>> import matplotlib.pyplot as plt
        >>> from firl_torchrl.exact.terrain_lattice import TerrainLayout
        >>> fig, ax = plt.subplots()
        >>> mesh = draw_terrain(ax, TerrainLayout(), legend=True)
        >>> "slip region edge (u = 1)" in ax.get_legend_handles_labels()[1]
        True
        >>> plt.close(fig)
    """
    import torch
    from matplotlib.lines import Line2D

    P = terrain
    xf = torch.linspace(P.x_range[0], P.x_range[1], 200, dtype=torch.float64)
    yf = torch.linspace(P.y_range[0], P.y_range[1], 240, dtype=torch.float64)
    YF, XF = torch.meshgrid(yf, xf, indexing="ij")
    rate = P.worst_rate(XF, YF)
    mesh = None
    if shade:
        mesh = ax.pcolormesh(XF, YF, rate, cmap="Reds", shading="auto", vmin=0, vmax=P.lam_max)
    ax.contour(XF, YF, rate, levels=[P.lam_max / 2], colors="darkred", linewidths=1.0)
    cs = ax.contour(XF, YF, P.height(XF, YF), levels=levels, colors="k", linewidths=0.5, alpha=0.6)
    ax.clabel(cs, fmt="%.1f", fontsize=6)
    ax.plot(*P.start, "ko", ms=8, zorder=5)
    ax.add_patch(plt.Circle(P.goal, P.goal_radius, color="gold", ec="k", zorder=5))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, across the slope)")
    ax.set_ylabel("y (m, uphill)")
    if legend:
        ax.add_line(Line2D([], [], color="darkred", lw=1.0, label="slip region edge (u = 1)"))
        ax.plot([], [], "ko", ms=6, label="start")
        ax.plot([], [], "o", color="gold", mec="k", ms=8, label="goal")
    return mesh


def draw_exact_paths(
    ax,
    exact: Mapping[str, Any],
    *,
    colors: Sequence[Any] | Mapping[str, Any] | None = None,
    offsets: Sequence[float] | None = None,
    labels: Mapping[str, str] | None = None,
    **line_kw: Any,
) -> list:
    """Draw exact optimal paths ``{label: [K, >=2] plan positions}`` on ``ax``.

    Args:
        ax: the axes (plan view).
        exact: the paths (``x, y`` the first two columns), labelled by their keys.
        colors: one colour per path (in order, or by key); default :data:`EXACT_COLORS`.
        offsets: an ``x`` offset per path (m), to tell overlapping paths apart.
        labels: legend labels by key (default: the keys).
        **line_kw: ``Axes.plot`` keywords (``lw``, ``ls``, ``zorder``, ...).

    Returns:
        The drawn lines.

    Examples:
        >>> import matplotlib.pyplot as plt, torch
        >>> fig, ax = plt.subplots()
        >>> lines = draw_exact_paths(ax, {"(a)": torch.tensor([[0.0, 0.0], [0.0, 10.0]])}, ls="--")
        >>> lines[0].get_label(), lines[0].get_linestyle()
        ('(a)', '--')
        >>> plt.close(fig)
    """
    keys = list(exact)
    if colors is None:
        colors = EXACT_COLORS
    if not isinstance(colors, Mapping):
        colors = {k: colors[i % len(colors)] for i, k in enumerate(keys)}
    lines = []
    for i, k in enumerate(keys):
        p = exact[k]
        p = p.detach().cpu().numpy() if hasattr(p, "detach") else p
        off = offsets[i] if offsets is not None else 0.0
        (line,) = ax.plot(
            p[:, 0] + off,
            p[:, 1],
            color=colors[k],
            label=(labels or {}).get(k, k),
            **line_kw,
        )
        lines.append(line)
    return lines


def pareto(
    rows: Sequence[Mapping[str, Any]],
    path: str | Path,
    title: str = "",
    baseline: str = "ppo",
    summary: Sequence[Mapping[str, Any]] | None = None,
) -> Path:
    """Energy (divided by ``baseline``'s on the same task and seed) against CVaR_0.1 cost.

    Small dots: one per (method, seed) (``rows``). Diamonds: without ``summary``, the mean
    over seeds; with ``summary`` (``compare``'s :func:`~firl_torchrl.recipes.compare.summary_rows`
    with pooled intervals), each method's energy mean over seeds (``energy_norm``) with a
    horizontal error bar of its std over seeds (``energy_norm_std``), at the CVaR_0.1 of the
    pooled episodes (``cvar_cost_pooled``) with a vertical error bar from its bootstrap 95%
    interval over episodes (``cvar_cost_ci_low`` to ``cvar_cost_ci_high``).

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
    pooled = {
        r["method"]: r for r in (summary or ()) if "cvar_cost_pooled" in r and "energy_norm" in r
    }
    fig, ax = plt.subplots(figsize=(5.5, 4.4))
    for m in methods:
        pts = [(r["energy_norm"], r["cvar_cost"]) for r in rows if r["method"] == m]
        xs, ys = zip(*pts)
        ax.scatter(xs, ys, color=colors[m], alpha=0.4, s=20)
        if m in pooled:
            s = pooled[m]
            y = s["cvar_cost_pooled"]
            sd = s.get("energy_norm_std", 0.0)
            ax.errorbar(
                [s["energy_norm"]],
                [y],
                xerr=[[0.0 if math.isnan(sd) else sd]] * 2,
                yerr=[[y - s["cvar_cost_ci_low"]], [s["cvar_cost_ci_high"] - y]],
                color=colors[m],
                capsize=3,
                lw=1.2,
                zorder=3,
            )
            x_mean, y_mean = s["energy_norm"], y
        else:
            x_mean, y_mean = sum(xs) / len(xs), sum(ys) / len(ys)
        ax.scatter(
            [x_mean],
            [y_mean],
            color=colors[m],
            s=90,
            marker="D",
            edgecolor="black",
            label=m,
            zorder=4,
        )
    ax.scatter([], [], color="gray", alpha=0.4, s=20, label="one seed")
    if pooled:
        ax.errorbar(
            [math.nan],
            [math.nan],
            xerr=[1.0],
            yerr=[1.0],
            color="gray",
            marker="D",
            mec="black",
            capsize=3,
            label="pooled episodes: CVaR with bootstrap 95% CI (vertical),\n"
            "energy mean ± std over seeds (horizontal)",
        )
        ylabel = (
            "CVaR$_{0.1}$ episode cost (lower is safer)\n"
            "diamonds: the seeds' episodes pooled; dots: one seed"
        )
    else:
        ax.scatter(
            [], [], color="gray", s=90, marker="D", edgecolor="black", label="mean over seeds"
        )
        ylabel = "CVaR$_{0.1}$ episode cost (lower is safer)"
    ax.set_xlabel(f"energy / {baseline}'s energy (same task and seed)")
    ax.set_ylabel(ylabel)
    ax.set_title(title or "energy-risk trade-off")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)


#: the note a learning-curve panel shows when no training episode ended in any run
NO_EPISODE_NOTE = (
    "no training episode ended\nin {frames} frames per run,\nso there is no curve to draw\n"
    "(episodes outlast the short run;\nthe evaluation table still holds)"
)


def learning_curves(
    histories: Mapping[str, Sequence[Sequence[Mapping[str, float]]]],
    path: str | Path,
    title: str = "",
) -> Path:
    """Training success rate and CVaR_0.1 episode cost against frames, per method.

    Line: the mean over seeds; band: the min/max over seeds (both in the legend). A panel
    with nothing to draw (no training episode ended within the runs, e.g. a short run on a
    long-horizon task) says so in the panel instead of staying blank.

    Examples:
        >>> import tempfile, os
        >>> runs = {"ppo": [[{"frames": 64, "train/reward": 0.1}]]}  # no episode ended
        >>> p = learning_curves(runs, os.path.join(tempfile.mkdtemp(), "c.png"))
        >>> p.stat().st_size > 0
        True
    """
    colors = _colors(list(histories))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    trained = max(
        (h.get("frames", 0) for runs in histories.values() for run in runs for h in run),
        default=0,
    )
    for ax, key, label in (
        (axes[0], "train/success_rate", "success rate (last 200 episodes)"),
        (axes[1], "train/episode_cost_cvar0.1", "CVaR$_{0.1}$ episode cost"),
    ):
        drawn = False
        for m, runs in histories.items():
            curves = [[(h["frames"], h[key]) for h in run if key in h] for run in runs]
            curves = [c for c in curves if c]
            if not curves:
                continue
            n = min(len(c) for c in curves)
            xs = [curves[0][i][0] for i in range(n)]
            vals = [[c[i][1] for c in curves] for i in range(n)]
            mean = [sum(v) / len(v) for v in vals]
            seeds = f"{len(curves)} seed" if len(curves) == 1 else f"mean of {len(curves)} seeds"
            ax.plot(xs, mean, color=colors[m], label=f"{m} ({seeds})")
            ax.fill_between(
                xs, [min(v) for v in vals], [max(v) for v in vals], color=colors[m], alpha=0.15
            )
            drawn = True
        if not drawn:
            ax.text(
                0.5,
                0.5,
                NO_EPISODE_NOTE.format(frames=f"{int(trained):,}"),
                ha="center",
                va="center",
                fontsize=8,
                color="dimgray",
                transform=ax.transAxes,
                wrap=True,
            )
        ax.set_xlabel("frames")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    from matplotlib.patches import Patch

    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        handles.append(Patch(color="gray", alpha=0.15))
        labels.append("band: min/max over seeds")
        axes[0].legend(handles, labels, fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def _inside(x: Any, y: Any, terrain: Any, margin: float = 0.5) -> bool:
    """Whether a plan path stays within ``margin`` m of the layout's grid."""
    (x0, x1), (y0, y1) = terrain.x_range, terrain.y_range
    return bool(
        x.min() >= x0 - margin
        and x.max() <= x1 + margin
        and y.min() >= y0 - margin
        and y.max() <= y1 + margin
    )


def trajectories(
    paths: Mapping[str, Sequence[Any] | Mapping[int, Sequence[Any]]],
    path: str | Path,
    task: str = "",
    terrain: Any | None = None,
    exact: Mapping[str, Any] | None = None,
) -> Path:
    """Deterministic root paths ``[T, 3]`` of each method over the terrain, every seed.

    ``paths[method]`` is ``{seed: [paths]}`` (one line style per seed, the seeds named in
    the title) or a plain list of paths. The axis limits cover every path and the scene.

    With ``terrain`` (a :class:`~firl_torchrl.exact.terrain_lattice.TerrainLayout`): plan
    view over :func:`draw_terrain` (height contours, slip region, goal), and ``exact``
    (``{label: [K, 2] plan path}``, e.g. :func:`firl_torchrl.recipes.compare.exact_paths`)
    drawn thin and dashed beneath the learned paths (:func:`draw_exact_paths`), labelled
    "exact ...". Without it (``compare`` passes the seeds' terrain for ``DirectionalTerrain``),
    a ``DirectionalTerrain...`` task gets the plan view of the contour layout
    (``DirectionalTerrain-contour``: slip disc at (4, 0), steep band, goal (8, 0)), any other
    an x-z profile.

    Examples:
        >>> import tempfile, os, torch
        >>> p = torch.tensor([[0.0, 0.0, 0.0], [10.0, 1.0, 0.0]])
        >>> out = trajectories({"ppo": {0: [p], 1: [p]}}, os.path.join(tempfile.mkdtemp(), "t.png"),
        ...                    task="DirectionalTerrain-contour")
        >>> out.stat().st_size > 0
        True
    """
    colors = _colors(list(paths))
    by_seed = {
        m: dict(ps) if isinstance(ps, Mapping) else {None: list(ps)} for m, ps in paths.items()
    }
    seeds = list(dict.fromkeys(s for d in by_seed.values() for s in d if s is not None))
    styles = {s: ("-", "--", ":", "-.")[i % 4] for i, s in enumerate(seeds)}
    plan = terrain is not None or str(task).startswith("DirectionalTerrain")
    xs, ys = [], []
    if terrain is not None:
        fig, ax = plt.subplots(figsize=(7.5, 9.0))
        draw_terrain(ax, terrain, legend=True)
        xs += [float(v) for v in terrain.x_range]  # the whole layout in view
        ys += [float(v) for v in terrain.y_range]
        if exact:
            draw_exact_paths(
                ax,
                exact,
                labels={k: f"exact {k}" for k in exact},
                ls=(0, (4, 2)),
                lw=1.3,
                alpha=0.9,
                zorder=2,
            )
    elif plan:
        from matplotlib.patches import Circle

        fig, ax = plt.subplots(figsize=(7, 3.8))
        ax.add_patch(Circle((4.0, 0.0), 1.0, color="red", alpha=0.15, label="slip zone"))
        ax.axhspan(1.2, 3.0, color="gray", alpha=0.15, label="steep band (26 deg)")
        ax.plot([0], [0], "ko")
        ax.plot([8], [0], "k*", markersize=12, label="goal")
        xs += [-0.5, 9.0]  # start, zone and goal always in view
        ys += [-1.5, 3.0]
        ax.set_xlabel("x across the 12 deg slope (m)")
        ax.set_ylabel("y uphill (m)")
    else:
        fig, ax = plt.subplots(figsize=(7, 3.8))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
    leaving = 0  # with a terrain the frame is the layout's: paths that leave it are clipped
    for m, per_seed in by_seed.items():
        first = True
        for s, ps in per_seed.items():
            for p in ps:
                p = p.detach().cpu().numpy() if hasattr(p, "detach") else p
                x, y = p[:, 0], (p[:, 1] if plan else p[:, 2])
                if terrain is None:
                    xs += [float(x.min()), float(x.max())]
                    ys += [float(y.min()), float(y.max())]
                elif not _inside(x, y, terrain):
                    leaving += 1
                ax.plot(
                    x,
                    y,
                    color=colors[m],
                    ls=styles.get(s, "-"),
                    alpha=0.7,
                    lw=1.2,
                    label=m if first else None,
                    zorder=3,
                )
                first = False
    for s in seeds:  # the line style of each seed
        ax.plot([], [], color="gray", ls=styles[s], label=f"seed {s}")
    if xs:
        pad_x = 0.05 * (max(xs) - min(xs)) or 0.5
        pad_y = 0.05 * (max(ys) - min(ys)) or 0.5
        ax.set_xlim(min(xs) - pad_x, max(xs) + pad_x)
        ax.set_ylim(min(ys) - pad_y, max(ys) + pad_y)
    which = (
        f"seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))}" if seeds else "all runs"
    )
    ax.grid(alpha=0.3)
    if terrain is not None:
        what = " and the exact optima (dashed)" if exact else ""
        clipped = f"; {leaving} path(s) leave the layout, clipped" if leaving else ""
        ax.set_title(
            f"{task}: deterministic paths, {which}{what}\n(contours: height, m; shading: slip "
            f"hazard, worst heading{clipped})",
            fontsize=10,
        )
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.07), ncol=2)
    else:
        ax.set_title(f"{task}: deterministic paths, {which}")
        ax.legend(fontsize=7, loc="best", ncol=2)
    if plan:
        ax.set_aspect("equal", adjustable="box")  # keeps the limits, shrinks the box
    return _save(fig, path)


def _point_and_bar(
    row: Mapping[str, Any], key: str, rate: bool
) -> tuple[float, float, float, bool]:
    """``(y, low, high, pooled)`` of one row's ``key``: the pooled value and its interval where
    the row has them (``<key>_ci_low`` / ``_ci_high``, a Wilson interval for a rate, the
    bootstrap for a CVaR: :func:`~firl_torchrl.recipes.compare.summary_rows`), else the mean ±
    std over seeds, a rate's bar clipped to ``[0, 1]``."""
    low, high = row.get(f"{key}_ci_low"), row.get(f"{key}_ci_high")
    if low is not None and high is not None and not (math.isnan(low) or math.isnan(high)):
        y = float(row.get(f"{key}_pooled", row[key]))
        return y, float(low), float(high), True
    y, sd = float(row[key]), row.get(f"{key}_std", 0.0)
    sd = 0.0 if (sd is None or math.isnan(sd)) else float(sd)
    low, high = y - sd, y + sd
    if rate:
        low, high = max(low, 0.0), min(high, 1.0)
    return y, low, high, False


def robustness(rows: Sequence[Mapping[str, Any]], path: str | Path, title: str = "") -> Path:
    """Success rate and CVaR_0.1 episode cost against slope angle, per method.

    Each point is the rate or CVaR over the pooled evaluation episodes of the method's seeds,
    its bar the Wilson 95% interval of the rate or the bootstrap 95% interval of the CVaR
    (the rows of ``firl sweep-slope``, as the tables), so a rate's bar stays inside [0, 1].
    Rows without those intervals are drawn as mean ± std over seeds, a rate's bar clipped to
    [0, 1]; the figure's footnote says which.
    """
    methods = list(dict.fromkeys(r["method"] for r in rows))
    colors = _colors(methods)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    for ax, key, label, interval in (
        (axes[0], "success_rate", "success rate", "Wilson"),
        (axes[1], "cvar_cost", "CVaR$_{0.1}$ cost", "bootstrap"),
    ):
        kinds = set()
        for m in methods:
            pts = sorted(
                (r["slope_deg"], *_point_and_bar(r, key, key == "success_rate"))
                for r in rows
                if r["method"] == m
            )
            xs, ys, lows, highs, pooled = zip(*pts)
            kinds.update(pooled)
            bars = [[y - lo for y, lo in zip(ys, lows)], [hi - y for y, hi in zip(ys, highs)]]
            ax.errorbar(xs, ys, yerr=bars, color=colors[m], marker="o", capsize=3, label=m)
        notes = {
            True: f"pooled episodes, {interval} 95% interval",
            False: "mean ± std over seeds"
            + (", clipped to [0, 1]" if key == "success_rate" else ""),
        }
        ax.set_title("; ".join(notes[k] for k in sorted(kinds, reverse=True)), fontsize=8)
        ax.set_xlabel("slope (deg)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-0.03, 1.03)
    axes[0].legend(fontsize=8)
    fig.suptitle(title or "robustness to slope")
    return _save(fig, path)
