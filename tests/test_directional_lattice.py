"""The lattice model of DirectionalTerrain-contour: construction and the exact mean-vs-CVaR
claim on the Finsler-shaped reward."""

from __future__ import annotations

import math

import pytest
import torch

from firl_torchrl.envs.directional import DirectionalTerrain
from firl_torchrl.envs.tabular import TabularEnv
from firl_torchrl.exact.directional_lattice import directional_lattice


@pytest.fixture(scope="module")
def shaped():
    return directional_lattice(reward="shaped")


def _crosses(mdp, path) -> bool:
    xy = mdp.info["xy"][path]
    xy = xy[~torch.isnan(xy[:, 0])]
    cx, cy = mdp.info["slip_center"]
    return bool((torch.hypot(xy[:, 0] - cx, xy[:, 1] - cy) < mdp.info["slip_radius"] - 1e-9).any())


def test_shaped_mean_optimum_crosses_and_nested_cvar_detours(shaped):
    g = shaped.info["gamma"]
    mean, nested = shaped.solve(g, 1.0, tol=1e-9), shaped.solve(g, 0.1, tol=1e-9)
    pm, pn = shaped.most_likely_path(mean), shaped.most_likely_path(nested)
    assert _crosses(shaped, pm) and not _crosses(shaped, pn)
    em = shaped.evaluate(mean, g, episodes=4000, alpha=0.1)
    en = shaped.evaluate(nested, g, episodes=4000, alpha=0.1)
    assert em["fall"] > 0.15 and en["fall"] == 0.0 and en["success"] == pytest.approx(1.0)
    # each is optimal for its own objective
    assert em["mean_return"] > en["mean_return"]
    assert en["nested_value"] > em["nested_value"]
    assert en["cvar_return"] > em["cvar_return"]  # and the detour has the better static CVaR
    s = shaped.info["start_cell"]
    assert -nested.value[s].item() == pytest.approx(en["nested_value"], abs=1e-6)
    assert -mean.value[s].item() == pytest.approx(em["mean_return"], abs=1e-4)


def test_task_reward_mean_optimum_detours():
    mdp = directional_lattice(reward="task", cell=0.5)
    res = mdp.solve(mdp.info["gamma"], 1.0, tol=1e-9)
    assert not _crosses(mdp, mdp.most_likely_path(res))


def test_move_quantities_match_the_env_and_the_shaping():
    cell, speed = 0.25, 2.0
    mdp = directional_lattice(cell=cell, speed=speed, reward="task")
    env = DirectionalTerrain(seed=0)
    k = cell / (speed * env.dt)
    assert mdp.info["steps_per_move"] == pytest.approx(k)
    assert mdp.info["gamma"] == pytest.approx(0.99**k)
    assert mdp.info["horizon"] == math.floor(env.horizon / k)
    H, W = mdp.info["shape"]
    a_right = mdp.info["offsets"].index((0, 1))
    s = mdp.info["start_cell"]
    # along the contour: energy term only, sqrt(m) * cell; no climbing
    assert mdp.info["finsler"][s, a_right].item() == pytest.approx(cell)
    # straight through the disc centre row: p = 1 - 0.99^(k) for a move fully inside
    xy = mdp.info["xy"]
    inside = int(((xy[:, 0] - 4.0).abs() < 1e-9).logical_and(xy[:, 1].abs() < 1e-9).nonzero())
    assert mdp.info["slip"][inside, a_right].item() == pytest.approx(1 - 0.99**k)
    # shaped = task - cost_coef / dt * int F dt
    sh = directional_lattice(cell=cell, speed=speed, reward="shaped")
    diff = mdp.reward[:-1] - sh.reward[:-1]
    torch.testing.assert_close(diff, 0.02 / env.dt * mdp.info["finsler"][:-1])
    # uphill moves pay drift; uphill moves in the steep band are infeasible
    up = mdp.info["offsets"].index((1, 0))
    assert mdp.info["finsler"][s, up].item() > cell * math.sqrt(1 + math.tan(math.radians(12)) ** 2)
    steep = int(((xy[:, 1] - 1.25).abs() < 1e-9).logical_and(xy[:, 0].abs() < 1e-9).nonzero())
    assert not mdp.info["feasible"][steep, up]


def test_lattice_runs_in_tabular_env():
    mdp = directional_lattice(cell=0.5, connectivity=16)
    assert mdp.num_actions == 16
    env = TabularEnv(mdp, num_envs=8, seed=0)
    td = env.rollout(5, break_when_any_done=False)
    assert td["next", "observation"].shape == (8, 5, 4)


def test_bad_input():
    with pytest.raises(ValueError, match="reward"):
        directional_lattice(reward="finsler")
    with pytest.raises(ValueError, match="connectivity"):
        directional_lattice(connectivity=4)
    with pytest.raises(ValueError, match="speed"):
        directional_lattice(speed=0.0)
    with pytest.raises(ValueError, match="finsler"):
        directional_lattice(finsler={"w_energy": 1.0, "gain": 2.0})
    with pytest.raises(ValueError, match="slip_prob"):
        directional_lattice(slip_prob=2.0)


def test_reach_moves_choose_the_speed():
    """reach=R: every move of up to R cells per axis in the same time T = cell / speed, so a
    j-cell move runs at j * speed per axis; the king moves come first and reach 1 is the
    8-connected model itself."""
    from firl_torchrl.geometry.distance import lattice_offsets

    offs = lattice_offsets(8, reach=3)
    assert len(offs) == 48 == len(set(offs))
    assert offs[:8] == lattice_offsets(8)
    assert max(max(abs(i), abs(j)) for i, j in offs) == 3 and (0, 0) not in offs
    one = directional_lattice(cell=0.5, speed=1.0, reward="shaped")
    same = directional_lattice(cell=0.5, speed=1.0, reward="shaped", reach=1)
    torch.testing.assert_close(one.reward, same.reward)
    two = directional_lattice(cell=0.5, speed=1.0, reward="shaped", reach=2)
    assert two.num_actions == 24
    # the king moves are the same moves (same time, same speed)
    torch.testing.assert_close(two.info["finsler"][:, :8], one.info["finsler"])
    torch.testing.assert_close(two.info["slip"][:, :8], one.info["slip"])
    # a two-cell move along the contour covers twice the plan length in the same k steps
    s, right = two.info["start_cell"], two.info["offsets"].index((0, 1))
    right2 = two.info["offsets"].index((0, 2))
    assert two.info["length"][s, right2].item() == pytest.approx(2 * two.info["length"][s, right])
    assert two.info["steps_per_move"] == pytest.approx(one.info["steps_per_move"])
    # the choice of speed can only help the mean optimum (its moves include the old ones)
    g = one.info["gamma"]
    assert two.nested_value(g, 1.0, tol=1e-9) >= one.nested_value(g, 1.0, tol=1e-9) - 1e-9


def test_reach_bad_input():
    with pytest.raises(ValueError, match="reach"):
        directional_lattice(reach=0)
    with pytest.raises(ValueError, match="connectivity=8"):
        directional_lattice(reach=2, connectivity=16)


def test_speed_choice_matches_the_learners_crossing_and_still_detours_at_quarter():
    """With speeds up to 3 m/s per axis (reach 3) the mean optimum crosses with P(fall) 0.125,
    the learned crossing policies' 0.125-0.134 (docs/risk_measurements.md, "The exact switch over lattice
    models"); the nested CVaR_0.25 optimum still detours, and the switch lies in (0.5, 0.6)."""
    mdp = directional_lattice(cell=0.25, speed=1.0, reach=3, reward="shaped")
    g = mdp.info["gamma"]

    def fall(alpha):
        res = mdp.solve(g, alpha, tol=1e-9)
        return mdp.evaluate(res, g, episodes=1, alpha=alpha)["fall"]

    assert fall(1.0) == pytest.approx(0.125, abs=0.005)
    assert fall(0.6) > 0.1
    assert fall(0.5) == 0.0 and fall(0.25) == 0.0


def test_the_env_and_its_lattice_read_one_layout():
    """DirectionalLayout (geometry/terrain.py) is the env's arguments with the env's defaults:
    the lattice model builds it instead of an env, so the two cannot drift apart."""
    import dataclasses
    import inspect

    from firl_torchrl.envs.directional import xy_pair
    from firl_torchrl.geometry.terrain import DirectionalLayout
    from firl_torchrl.geometry.terrain import xy_pair as home

    params = inspect.signature(DirectionalTerrain.__init__).parameters
    fields = dataclasses.fields(DirectionalLayout)
    assert {f.name: f.default for f in fields} == {f.name: params[f.name].default for f in fields}
    assert set(params) - {f.name for f in fields} == {"self", "num_envs", "seed", "device"}
    assert xy_pair is home  # the old import path keeps working
    env = DirectionalTerrain(num_envs=3, seed=0, wind=(0.3, -0.2), steep_y=0.9)
    layout = DirectionalLayout(wind=(0.3, -0.2), steep_y=0.9)
    y = torch.linspace(-3.0, 3.0, 61)
    assert torch.equal(env.height(y), layout.height(y))
    for a, b in zip(env.gradient(y), layout.gradient(y)):
        assert torch.equal(a, b)
    for f in fields:
        assert getattr(env, f.name) == getattr(layout, f.name), f.name
    with pytest.raises(TypeError, match="windd"):
        directional_lattice(windd=1.0)
