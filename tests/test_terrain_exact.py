"""The seeds' terrain lattice model (firl_torchrl.exact.terrain_lattice): its exact optima
show the seeds' picture with a margin over the traps, and its solver is the library's.

The full default layout (0.25 m cells, 16 moves), not a coarser lattice: the four exact
solves take about a second."""

from __future__ import annotations

import pytest
import torch

from firl_torchrl.exact import value_iteration
from firl_torchrl.exact.terrain_lattice import (
    OBJECTIVES,
    TerrainLayout,
    TravelTimeOperator,
    path_report,
    policy_value,
    solve_terrain,
    straight_policy,
    terrain_lattice,
)


@pytest.fixture(scope="module")
def exact():
    layout = TerrainLayout()
    mdps = {k: terrain_lattice(layout, k) for k in ("task", "shaped")}
    out = {}
    for tag, (kind, alpha) in OBJECTIVES.items():
        res = solve_terrain(mdps[kind], alpha)
        assert res.converged
        out[tag] = path_report(mdps[kind], res.policy)
    return mdps, out


def test_a_goes_straight_up_through_the_slip_region(exact):
    _, r = exact
    a = r["a"]
    assert a["enters_slip_region"] and a["umax"] > 1.3
    # the fall line x = 0, but for one cell's sidestep (0.25 m) near the goal
    assert a["max_abs_x"] <= 0.25 and a["switchbacks"] <= 1
    assert 0.02 < a["p_fall"] < 0.1 and a["reached"]


def test_d_tacks_and_avoids_the_slip_region(exact):
    _, r = exact
    d = r["d"]
    assert not d["enters_slip_region"] and d["reached"]
    assert d["switchbacks"] >= 2
    assert d["p_fall"] < 0.05 * r["a"]["p_fall"]


def test_b_and_d_differ_and_d_is_safer(exact):
    """With the shaped fall ``cost_coef * fall_penalty`` (5.4) the shaped mean optimum (b)
    curves once round the slip region; the nested-CVaR optimum (d) tacks wider and falls
    6.8x less often (docs/terrain_exact.md): FiRL's optimum is not PPO+Finsler's here."""
    _, r = exact
    b, d = r["b"], r["d"]
    assert b["cells"] != d["cells"]
    assert not b["enters_slip_region"] and b["reached"] and b["switchbacks"] < d["switchbacks"]
    assert d["p_fall"] < b["p_fall"] / 5


def test_every_optimum_beats_the_traps_by_a_margin(exact):
    """The margin a learner can find: every optimum's V*(start) over standing still (worth 0
    exactly) is at least 0.4 of the task objective's, and the shaped optima beat heading
    straight for the goal by far (docs/terrain_exact.md: b/a 0.54, d/c 0.56)."""
    mdps, r = exact
    value = {}
    for tag, (kind, alpha) in OBJECTIVES.items():
        m = mdps[kind]
        s0 = m.info["start_cell"]
        value[tag] = float(policy_value(m, alpha, solve_terrain(m, alpha).policy)[s0])
        straight = float(policy_value(m, alpha, straight_policy(m))[s0])
        assert value[tag] > straight
        if kind == "shaped":
            assert value[tag] - straight > 15.0
    assert value["b"] / value["a"] >= 0.4 and value["d"] / value["c"] >= 0.4
    assert value["b"] > 15.0 and value["d"] > 15.0


def test_policy_value_is_the_solvers_at_the_optimum(exact):
    mdps, _ = exact
    for kind, alpha in (("task", 1.0), ("shaped", 0.1)):
        m = mdps[kind]
        res = solve_terrain(m, alpha)
        live = ~m.terminal
        V = policy_value(m, alpha, res.policy)
        assert torch.allclose(V[live], -res.value[live], atol=1e-6)


def test_d_has_lower_cvar_cost_and_energy_than_a(exact):
    _, r = exact
    a, d = r["a"], r["d"]
    assert d["cost_cvar"] < 0.5 * a["cost_cvar"]
    assert d["energy"] < a["energy"]
    # the pitfall the doc states: mechanical work alone does not favour the tack
    assert d["work"] > a["work"]


def test_c_avoids_the_slip_region_with_a_detour(exact):
    _, r = exact
    a, c, d = r["a"], r["c"], r["d"]
    assert not c["enters_slip_region"] and c["reached"]
    assert c["length"] > a["length"] and c["p_fall"] < 0.1 * a["p_fall"]
    # as docs/terrain_exact.md reports: (c) is costlier and riskier than (d), not longer
    assert c["cost_cvar"] > d["cost_cvar"] and c["p_fall"] > d["p_fall"]


def test_path_report_matches_the_solver(exact):
    """The exact path score equals the solver's value at the start (mean objectives)."""
    mdps, _ = exact
    for kind in ("task", "shaped"):
        mdp = mdps[kind]
        res = solve_terrain(mdp, 1.0)
        rep = path_report(mdp, res.policy)
        v0 = float(-res.value[mdp.info["start_cell"]])
        assert rep[f"{kind}_mean"] == pytest.approx(v0, abs=1e-6)


def test_travel_time_operator_is_the_librarys_with_a_constant_discount():
    """Every d = g: the library's operator of the MDP with entry rewards g * terminal_reward."""
    mdp = terrain_lattice(TerrainLayout(cell=0.5, x_range=(-3.0, 3.0)), "shaped")
    g = 0.97
    const = torch.full_like(mdp.info["discount"], g)
    ours = value_iteration(
        TravelTimeOperator(mdp, 0.1, const), tol=1e-10, eval_steps=0, extrapolate=False
    )
    scaled = terrain_lattice(TerrainLayout(cell=0.5, x_range=(-3.0, 3.0)), "shaped")
    scaled.terminal_reward = scaled.terminal_reward * g
    lib = scaled.solve(g, 0.1, tol=1e-10)
    live = ~mdp.terminal
    assert torch.allclose(ours.value[live], lib.value[live], atol=1e-7)


def test_layout_validation():
    with pytest.raises(ValueError, match="mu_along"):
        TerrainLayout(mu_along=-0.1)
    with pytest.raises(ValueError, match="gamma"):
        TerrainLayout(gamma=1.0)
    with pytest.raises(ValueError, match="reward"):
        terrain_lattice(reward="cost")
    with pytest.raises(ValueError, match="goal_radius"):
        terrain_lattice(TerrainLayout(goal_radius=0.01, goal=(0.1, 10.1)))
