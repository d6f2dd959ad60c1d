"""The DirectionalTerrain recipe (recipes/conf/task/DirectionalTerrain.yaml): the
lattice's Finsler cost and fall cost in the shaping, and ``firl train`` runs on it."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from conftest import TINY
from firl_torchrl import FinslerTransform
from firl_torchrl.cli import main
from firl_torchrl.envs.seeds_terrain import SeedsTerrain
from firl_torchrl.exact.terrain_lattice import (
    TerrainLayout,
    path_report,
    solve_terrain,
    terrain_lattice,
)
from firl_torchrl.recipes.config import compose
from firl_torchrl.recipes.graph import make_env_factory
from firl_torchrl.transforms import FallCost
from test_seeds_terrain import follow


def test_recipe_has_the_lattices_weights():
    cfg = compose(["task=DirectionalTerrain", "method=firl"])
    P = TerrainLayout()
    fin = cfg.task.finsler
    assert (fin.w_energy, fin.w_drift, fin.beta, fin.w_friction) == (1.0, 1.0, 1.0, 0.0)
    assert fin.grade_gain == P.grade_gain and fin.up_key is None
    assert cfg.method.finsler.grade_gain == P.grade_gain
    env = make_env_factory(cfg, seed=0)()
    dt = env.base_env.dt
    # per step: reward_coef * F = the lattice's cost_coef * int F dt
    assert cfg.task.cost_coef == pytest.approx(P.cost_coef * dt)
    # every method discounts per step as the lattice per 0.25 m at 1 m/s
    assert (
        cfg.ppo.gamma
        == cfg.task.gamma
        == pytest.approx(P.gamma ** (P.speed * dt / P.discount_length))
    )
    assert compose(["task=SlopedHopper-12", "method=ppo"]).ppo.gamma == 0.99
    assert cfg.task.fall_penalty == P.fall_penalty and cfg.task.fall_cost
    finsler = [t for t in env.transform if isinstance(t, FinslerTransform)]
    assert len(finsler) == 1 and finsler[0].up_key is None
    assert float(finsler[0].cost.grade_gain) == P.grade_gain
    assert any(isinstance(t, FallCost) for t in env.transform)


def test_continuous_cost_of_the_straight_climb_is_the_lattices():
    """``sum F dt`` along the lattice's straight path (a), with the recipe's FinslerTransform,
    is the lattice's Finsler path cost (246.6) within 3% (the follower's speed and wobble)."""
    torch.set_num_threads(1)
    cfg = compose(["task=DirectionalTerrain", "method=firl"])
    fin = OmegaConf.to_container(cfg.task.finsler, resolve=True)
    mdp = terrain_lattice(TerrainLayout(), "task")
    rep = path_report(mdp, solve_terrain(mdp, 1.0).policy)
    path = mdp.info["xy"][rep["cells"]].float()
    env = SeedsTerrain(num_envs=16, seed=0, start_noise=0.0, terrain={"lam_max": 0.0})
    transform = FinslerTransform(**fin)
    total = torch.zeros(env.num_envs)
    running = torch.ones(env.num_envs, dtype=torch.bool)
    original_step = env.step

    def step(td):
        out = original_step(td)
        nxt = out["next"]
        total.add_(torch.where(running, transform.compute(nxt)[:, 0] * env.dt, 0.0))
        running.mul_(~nxt["task", "success"][:, 0])
        return out

    env.step = step
    r = follow(env, path, speed=1.0, look=0.35)
    assert r["falls"] == 0  # 248.7 on this machine
    assert float(total.mean()) == pytest.approx(rep["finsler"], rel=0.03)


def test_firl_trains_one_iteration(tmp_path):
    run = tmp_path / "run"
    args = ["train", "task=DirectionalTerrain", "method=firl", f"run_dir={run}"]
    assert main([*args, "max_iterations=1", *TINY]) == 0
    cfg = OmegaConf.load(next(run.rglob("config.yaml")))
    assert cfg.task.id == "DirectionalTerrain" and cfg.task.finsler.grade_gain == 80.0
