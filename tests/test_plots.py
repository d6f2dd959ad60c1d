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
