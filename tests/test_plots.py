"""The comparison figures say what they show: every seed, data inside the axes, labels."""

from __future__ import annotations

import pytest
import torch

from firl_torchrl import plots


@pytest.fixture
def figures(monkeypatch):
    """The figures the plot functions save (captured before they are closed)."""
    saved = []
    real = plots._save

    def keep(fig, path):
        saved.append(fig)
        fig.canvas.draw()  # apply the aspect / limits as the PNG would
        return real(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    return saved


def _path(x_end: float, y: float) -> torch.Tensor:
    t = torch.linspace(0, 1, 20)
    return torch.stack([x_end * t, y * torch.sin(3.14 * t), torch.zeros(20)], -1)


def test_trajectories_show_every_seed_and_keep_the_paths_inside_the_axes(tmp_path, figures):
    paths = {
        "ppo": {s: [_path(8.0, 1.0 + s)] for s in (0, 1, 2)},
        "firl": {s: [_path(10.5 + s, -0.5)] for s in (0, 1, 2)},  # past the old x limit of 9
    }
    plots.trajectories(paths, tmp_path / "t.png", task="DirectionalTerrain-contour")
    ax = figures[-1].axes[0]
    assert "seeds 0, 1, 2" in ax.get_title()
    drawn = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == 20]
    assert len(drawn) == 6  # every seed of every method
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    for ln in drawn:
        assert x0 <= min(ln.get_xdata()) and max(ln.get_xdata()) <= x1
        assert y0 <= min(ln.get_ydata()) and max(ln.get_ydata()) <= y1
    labels = ax.get_legend_handles_labels()[1]
    assert {"seed 0", "seed 1", "seed 2", "ppo", "firl"} <= set(labels)


def test_learning_curve_bands_are_labelled(tmp_path, figures):
    run = [{"frames": 64 * i, "train/success_rate": 0.1 * i} for i in range(1, 4)]
    plots.learning_curves({"ppo": [run, run]}, tmp_path / "l.png")
    texts = [t.get_text() for t in figures[-1].axes[0].get_legend().get_texts()]
    assert "band: min/max over seeds" in texts and "ppo (mean of 2 seeds)" in texts


def test_learning_curves_without_an_ended_episode_say_so_in_each_panel(tmp_path, figures):
    """The quickstart's short runs end no training episode: each panel carries a note (issue 28),
    not two blank axes; one seed is "1 seed"."""
    runs = {"ppo": [[{"frames": 4096, "train/reward": 0.1}, {"frames": 8192}]], "firl": [[]]}
    plots.learning_curves(runs, tmp_path / "l.png")
    for ax in figures[-1].axes:
        notes = [t.get_text() for t in ax.texts]
        assert any("no training episode ended" in t and "8,192 frames" in t for t in notes), notes
        assert ax.get_legend() is None
    run = [{"frames": 64 * i, "train/success_rate": 0.1 * i} for i in range(1, 4)]
    plots.learning_curves({"ppo": [run]}, tmp_path / "one.png")
    assert not figures[-1].axes[0].texts  # a drawn curve needs no note
    texts = [t.get_text() for t in figures[-1].axes[0].get_legend().get_texts()]
    assert "ppo (1 seed)" in texts


def test_pareto_names_the_markers_and_the_energy_baseline(tmp_path, figures):
    rows = [
        {"method": "ppo", "energy_norm": 1.0, "cvar_cost": 3.0},
        {"method": "firl", "energy_norm": 0.9, "cvar_cost": 2.0},
    ]
    plots.pareto(rows, tmp_path / "p.png", baseline="ppo")
    ax = figures[-1].axes[0]
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "one seed" in texts and "mean over seeds" in texts
    assert "ppo's energy" in ax.get_xlabel() and "same task and seed" in ax.get_xlabel()


def test_the_comparison_table_names_its_energy_baseline():
    from firl_torchrl.recipes.compare import to_markdown

    md = to_markdown([{"method": "ppo", "energy_norm": 1.0}], "T", seeds=[0, 1], baseline="ppo")
    assert "over seeds 0, 1" in md
    assert "energy divided by ppo's on the same task and seed" in md


def test_pareto_with_the_pooled_summary_draws_both_error_bars(tmp_path, figures):
    rows = [
        {"method": m, "seed": s, "energy_norm": e, "cvar_cost": c}
        for m, s, e, c in [
            ("ppo", 0, 1.0, 3.0),
            ("ppo", 1, 1.0, 3.4),
            ("firl", 0, 0.8, 2.0),
            ("firl", 1, 0.9, 2.2),
        ]
    ]
    summary = [
        {
            "method": "ppo",
            "energy_norm": 1.0,
            "energy_norm_std": 0.0,
            "cvar_cost_pooled": 3.2,
            "cvar_cost_ci_low": 3.0,
            "cvar_cost_ci_high": 3.5,
        },
        {
            "method": "firl",
            "energy_norm": 0.85,
            "energy_norm_std": 0.07,
            "cvar_cost_pooled": 2.1,
            "cvar_cost_ci_low": 1.9,
            "cvar_cost_ci_high": 2.4,
        },
    ]
    plots.pareto(rows, tmp_path / "p.png", baseline="ppo", summary=summary)
    ax = figures[-1].axes[0]
    from matplotlib.container import ErrorbarContainer

    bars = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    firl = next(
        c for c in bars if len(c.lines[0].get_xdata()) and c.lines[0].get_xdata()[0] == 0.85
    )
    # the vertical bar spans the bootstrap interval, the horizontal one +- the seeds' std
    segs = [seg for coll in firl.lines[2] for seg in coll.get_segments()]
    spans = sorted((tuple(s[:, 0]), tuple(s[:, 1])) for s in segs)
    assert ((0.85, 0.85), (1.9, 2.4)) in [
        (tuple(map(float, x)), tuple(map(float, y))) for x, y in spans
    ]
    assert any(abs(float(x[0]) - 0.78) < 1e-9 and abs(float(x[1]) - 0.92) < 1e-9 for x, _ in spans)
    texts = " ".join(t.get_text() for t in ax.get_legend().get_texts())
    assert "one seed" in texts and "bootstrap 95% CI" in texts and "std over seeds" in texts


def test_trajectories_over_a_terrain_draw_the_exact_optima_beneath_the_paths(tmp_path, figures):
    from firl_torchrl.exact.terrain_lattice import TerrainLayout

    layout = TerrainLayout()
    t = torch.linspace(0, 1, 20)
    learned = torch.stack([3.0 * torch.sin(6 * t), 10.0 * t, torch.zeros(20)], -1)
    exact = {
        "(a) task, mean (PPO)": torch.stack([torch.zeros(7), torch.linspace(0, 10, 7)], -1),
        "(d) shaped, nested CVaR_0.1 (FiRL)": torch.stack(
            [4.0 * torch.sin(torch.linspace(0, 6, 9)), torch.linspace(0, 10, 9)], -1
        ),
    }
    plots.trajectories(
        {"ppo": {0: [learned]}, "firl": {0: [learned * 0.5]}},
        tmp_path / "t.png",
        task="DirectionalTerrain",
        terrain=layout,
        exact=exact,
    )
    ax = figures[-1].axes[0]
    labels = ax.get_legend_handles_labels()[1]
    assert {"exact (a) task, mean (PPO)", "exact (d) shaped, nested CVaR_0.1 (FiRL)"} <= set(labels)
    assert {"ppo", "firl", "seed 0", "goal", "slip region edge (u = 1)"} <= set(labels)
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    exact_a = lines["exact (a) task, mean (PPO)"]
    assert exact_a.get_zorder() < lines["ppo"].get_zorder()  # beneath the learned paths
    assert exact_a.get_linestyle() != "-" and exact_a.get_linewidth() < 2
    # the seeds' layout, not the contour layout's disc at (4, 0) and goal (8, 0)
    assert not any("slip zone" in lab or "steep band" in lab for lab in labels)
    goal = [p for p in ax.patches if hasattr(p, "center")]
    assert [tuple(map(float, p.center)) for p in goal] == [layout.goal]
    assert ax.collections  # height contours and the slip shading
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x0 <= layout.x_range[0] and x1 >= layout.x_range[1] and y0 <= 0 and y1 >= 10.5
    assert "exact optima" in ax.get_title()


def test_one_seed_is_named_in_the_singular(tmp_path, figures):
    plots.trajectories({"ppo": {0: [_path(8.0, 1.0)]}}, tmp_path / "t.png", task="T")
    title = figures[-1].axes[0].get_title()
    assert "seed 0" in title and "seeds 0" not in title, title


def _bar_extent(ax) -> tuple[float, float]:
    """The lowest and highest y that the axes' error bars reach."""
    from matplotlib.container import ErrorbarContainer

    ys = [
        y
        for c in ax.containers
        if isinstance(c, ErrorbarContainer)
        for coll in c.lines[2]
        for seg in coll.get_segments()
        for _, y in seg
    ]
    assert ys, "no error bars drawn"
    return min(ys), max(ys)


@pytest.mark.parametrize("pooled", [True, False], ids=["pooled-wilson", "std-only"])
def test_robustness_rate_bars_stay_inside_0_1(tmp_path, figures, pooled):
    """A seed that stands still (success 0 beside seeds at 0.9) made ± std run past [0, 1];
    the rate's bar is the Wilson interval over the pooled episodes (as the tables), and rows
    without one are clipped to [0, 1]."""
    from firl_torchrl.evaluation import wilson_interval

    rows = []
    for slope, rates in ((0.0, [0.0, 0.0, 0.9, 0.92, 0.0]), (6.0, [1.0, 0.98, 0.0, 1.0, 1.0])):
        mean = sum(rates) / len(rates)
        std = (sum((r - mean) ** 2 for r in rates) / (len(rates) - 1)) ** 0.5
        row = {
            "method": "firl",
            "slope_deg": slope,
            "success_rate": mean,
            "success_rate_std": std,
            "cvar_cost": 50.0,
            "cvar_cost_std": 40.0,
        }
        if pooled:
            k = round(mean * 5000)
            low, high = wilson_interval(k, 5000)
            row.update(
                success_rate_pooled=k / 5000,
                success_rate_ci_low=low,
                success_rate_ci_high=high,
                cvar_cost_pooled=52.0,
                cvar_cost_ci_low=51.0,
                cvar_cost_ci_high=53.5,
            )
        assert mean - std < 0 or mean + std > 1  # ± std would leave [0, 1]
        rows.append(row)
    plots.robustness(rows, tmp_path / "r.png")
    success, cvar = figures[-1].axes
    low, high = _bar_extent(success)
    assert 0.0 <= low and high <= 1.0, (low, high)
    if pooled:
        assert "Wilson 95%" in success.get_title() and "bootstrap 95%" in cvar.get_title()
        assert _bar_extent(cvar) == pytest.approx((51.0, 53.5))
    else:
        assert "clipped to [0, 1]" in success.get_title()


def test_the_docs_robustness_figure_is_drawn_from_pooled_intervals(tmp_path, figures):
    """docs/img/robustness_terrain.png's rows (docs/robustness_terrain.csv) carry the pooled
    Wilson intervals, and the figure drawn from them keeps every rate bar inside [0, 1]."""
    import csv
    from pathlib import Path

    page = Path(__file__).resolve().parents[1] / "docs" / "robustness_terrain.csv"
    with open(page, newline="") as f:
        rows = [
            {k: v if k == "method" else float(v) for k, v in r.items()} for r in csv.DictReader(f)
        ]
    assert all("success_rate_ci_low" in r for r in rows)
    plots.robustness(rows, tmp_path / "r.png")
    low, high = _bar_extent(figures[-1].axes[0])
    assert 0.0 <= low and high <= 1.0
