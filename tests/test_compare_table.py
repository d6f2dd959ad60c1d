"""``firl compare``'s table counts the seeds that reach the goal and the paths through the
slip region (the main job's "k of n seeds" and path columns)."""

from __future__ import annotations

import torch

from firl_torchrl.exact.terrain_lattice import TerrainLayout
from firl_torchrl.recipes.compare import REACH_MIN, classify_paths, summary_rows, to_markdown


def _seed_row(method: str, seed: int, success: float, slip: int) -> dict:
    return {
        "method": method,
        "seed": seed,
        "success_rate": success,
        "paths": 100,
        "slip_paths": slip,
        "goal_paths": round(100 * success),
    }


def test_a_seed_reaches_the_goal_from_REACH_MIN_on():
    per_seed = [
        _seed_row("ppo", 0, 0.9, 95),
        _seed_row("ppo", 1, REACH_MIN, 80),
        _seed_row("ppo", 2, REACH_MIN - 1e-3, 0),  # stood still: counted, not averaged away
        _seed_row("firl", 0, 0.0, 0),
    ]
    rows = summary_rows(per_seed, ["ppo", "firl"])
    assert [r["seeds_reaching"] for r in rows] == [2, 0]
    assert (rows[0]["slip_paths"], rows[0]["paths"]) == (175, 300)
    md = to_markdown(rows, "DirectionalTerrain", seeds=[0, 1, 2])
    head, _, ppo, firl = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert head.endswith("| reaches the goal | slip-region paths |")
    assert ppo.endswith("| 2 of 3 seeds | 175 of 300 |")
    assert firl.endswith("| 0 of 1 seed | 0 of 100 |")
    assert "at least 5% of their episodes" in md


def test_a_table_without_counts_keeps_its_columns():
    md = to_markdown([{"method": "ppo", "energy_norm": 1.0, "energy_norm_std": 0.0}], "T")
    assert "reaches the goal" not in md and "slip-region" not in md


def test_classify_paths_the_lattice_way():
    P = TerrainLayout()
    y = torch.linspace(0.0, 10.0, 81)
    straight = torch.stack((torch.zeros_like(y), y, torch.zeros_like(y)), -1)
    # a wide curve round the knoll (x up to 4 m) and a path that stands still at the start
    curve = torch.stack((4.0 * torch.sin(torch.pi * y / 10.0), y, torch.zeros_like(y)), -1)
    still = torch.zeros(50, 3)
    counts = classify_paths([straight, curve, still], P)
    assert counts == {"paths": 3, "slip_paths": 1, "goal_paths": 2}


def test_one_seed_and_undefined_cells_read_as_words():
    """Issue 28: one seed is "seed 0" / "1 seed", a column no seed defines is "n/a" with a
    note (not "nan ± nan"), and the energy columns name their unit."""
    rows = summary_rows(
        [
            {
                "method": "ppo",
                "success_rate": 0.0,
                "energy_norm": 1.0,
                "energy_per_metre": float("nan"),
            }
        ],
        ["ppo"],
    )
    md = to_markdown(rows, "T", seeds=[0], baseline="ppo")
    assert "over seed 0" in md and "seeds 0" not in md
    (line,) = [ln for ln in md.splitlines() if ln.startswith("| ppo")]
    assert "nan" not in line and "| n/a |" in line and line.endswith("| 0 of 1 seed |")
    assert "n/a: undefined on every seed" in md and "in joules" in md
