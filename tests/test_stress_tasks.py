"""The MuJoCo stress test's tasks (``Sloped<Robot>-<deg>-wind``, issue 42): the gust rule from
the model's masses, the gusts in both backends, and HalfCheetah's flip as a terminal event."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from conftest import rollout_observations
from firl_torchrl import keys
from firl_torchrl.envs import list_tasks, make_env, task_info
from firl_torchrl.envs.sloped import sloped_xml
from firl_torchrl.envs.sloped_gym import (
    FLIP_LIMIT,
    STRESS_GUST_FRACTION,
    STRESS_GUST_SCALE,
    stress_wind,
)

STRESS = {"Hopper": 12.0, "Walker2d": 5.0, "HalfCheetah": 5.0}


def test_stress_tasks_are_registered():
    for robot, angle in STRESS.items():
        task = f"Sloped{robot}-{angle:g}-wind"
        assert task in list_tasks()
        assert task_info(task)["family"] == "sloped_gym"


@pytest.mark.parametrize("robot", sorted(STRESS))
def test_gust_rule_from_the_models_mass(robot):
    angle = STRESS[robot]
    model = mujoco.MjModel.from_xml_path(sloped_xml(robot, angle))
    weight = model.body_mass.sum() * np.linalg.norm(model.opt.gravity)
    wind = stress_wind(robot, angle)
    assert wind.mean == 0.0 and wind.tau == 0.5
    rule = STRESS_GUST_FRACTION * weight * math.sin(math.radians(angle))
    assert wind.gust == pytest.approx(STRESS_GUST_SCALE[robot] * rule, rel=1e-9)
    env = make_env(f"Sloped{robot}-{angle:g}-wind", num_envs=2, seed=0)
    assert env.base_env.wind.gust == wind.gust


def test_the_issues_gust_levels():
    # the issue's figures: about 4.0, 2.5 and 1.5 N; Walker2d's doubled by its PPO pilot
    # (no fall in 50 episodes at 2.5 N: docs/notes/2026-12-25_stress-test.md)
    assert STRESS_GUST_SCALE == {"Hopper": 1.0, "Walker2d": 2.0, "HalfCheetah": 1.0}
    assert [round(stress_wind(r, a).gust, 1) for r, a in STRESS.items()] == [4.0, 5.1, 1.5]


def test_stress_task_is_the_calm_task_plus_gusts():
    calm = make_env("SlopedHopper-12", num_envs=2, seed=3)
    windy = make_env("SlopedHopper-12-wind", num_envs=2, seed=3)
    tuned = make_env("SlopedHopper-12", num_envs=2, seed=3, wind=stress_wind("Hopper", 12.0))
    torch.manual_seed(0)
    actions = torch.rand(40, 2, 3) * 2 - 1

    assert torch.equal(rollout_observations(windy, actions), rollout_observations(tuned, actions))
    assert not torch.equal(
        rollout_observations(windy, actions), rollout_observations(calm, actions)
    )


def test_explicit_wind_override_replaces_the_gusts():
    env = make_env("SlopedHopper-12-wind", num_envs=1, seed=0, wind=20.0)
    assert env.base_env.wind.mean == 20.0 and env.base_env.wind.gust == 0.0


@pytest.mark.parametrize("backend", ["batched", "gymnasium"])
def test_halfcheetah_flip_ends_the_episode_as_a_fall(backend):
    kwargs = {"num_envs": 1} if backend == "batched" else {}
    env = make_env("SlopedHalfCheetah-5-wind", seed=0, backend=backend, **kwargs)
    td = env.reset()
    # turn the torso upside down (rooty past vertical) and take one step
    if backend == "batched":
        sim = env.base_env
        qpos = sim._qpos[0].copy()
        qpos[2] = FLIP_LIMIT + 1.0
        sim.set_state(0, qpos, np.zeros(sim.model.nv))
    else:
        u = env.base_env._env.unwrapped
        qpos = u.data.qpos.copy()
        qpos[2] = FLIP_LIMIT + 1.0
        u.set_state(qpos, np.zeros(u.model.nv))
    td["action"] = torch.zeros(env.action_spec.shape)
    out = env.step(td)["next"]
    assert bool(out["terminated"].all())
    assert bool(out[keys.TASK_FALL].all())


def test_calm_halfcheetah_never_terminates_on_a_flip():
    env = make_env("SlopedHalfCheetah-5", num_envs=1, seed=0)
    env.reset()
    sim = env.base_env
    assert sim.flip_limit is None
    qpos = sim._qpos[0].copy()
    qpos[2] = math.pi
    sim.set_state(0, qpos, np.zeros(sim.model.nv))
    td = env.reset()
    sim.set_state(0, qpos, np.zeros(sim.model.nv))
    td["action"] = torch.zeros(env.action_spec.shape)
    assert not bool(env.step(td)["next", "terminated"].any())


def test_flip_limit_validation():
    from firl_torchrl.envs.batched import SlopedGymBatchEnv

    with pytest.raises(ValueError, match="flip_limit"):
        SlopedGymBatchEnv("HalfCheetah", 5.0, flip_limit=-1.0)
