"""The sloped walkers as gymnasium ids (``firl_torchrl.envs.gym_ids``)."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import firl_torchrl.envs.gym_ids as gym_ids
from firl_torchrl.envs.sloped import SLOPED_ROBOTS, measured_slope_deg, slope_axes

IDS = ["firl/SlopedHopper-12-v0", "firl/SlopedWalker2d-5-v0", "firl/SlopedHalfCheetah-5-v0"]


def test_the_registered_sloped_tasks_have_ids():
    assert list(gym_ids.GYM_IDS) == IDS
    wind = [i.replace("-v0", "-wind-v0") for i in IDS]
    assert list(gym_ids.GYM_STRESS_IDS) == wind
    assert gym_ids.register_gym_ids() == IDS + wind  # idempotent
    for env_id in IDS + wind:
        assert env_id in gym.registry


@pytest.mark.parametrize("robot", ["Hopper", "Walker2d", "HalfCheetah"])
def test_the_wind_ids_are_the_stress_tasks(robot):
    """``firl/Sloped<robot>-<deg>-wind-v0``: the stress test's gusts (its task's std) on the
    stock env, HalfCheetah's flip a termination, as the torchrl ``-wind`` tasks."""
    from firl_torchrl.envs.sloped_gym import FlipTermination, stress_wind

    (env_id,) = [i for i, (r, _) in gym_ids.GYM_STRESS_IDS.items() if r == robot]
    angle = gym_ids.GYM_STRESS_IDS[env_id][1]
    env = gym.make(env_id)
    wrappers = []
    e = env
    while hasattr(e, "env"):
        wrappers.append(e)
        e = e.env
    winds = [w for w in wrappers if hasattr(w, "wind")]
    assert len(winds) == 1
    assert winds[0].wind.gust == pytest.approx(stress_wind(robot, angle).gust)
    assert any(isinstance(w, FlipTermination) for w in wrappers) == (robot == "HalfCheetah")
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_id_builds_steps_and_passes_check_env(env_id):
    robot, angle = gym_ids.GYM_IDS[env_id]
    env = gym.make(env_id)
    stock = gym.make(SLOPED_ROBOTS[robot]["gym_id"])
    assert type(env.unwrapped) is type(stock.unwrapped)  # the stock v5 env
    assert env.spec.max_episode_steps == SLOPED_ROBOTS[robot]["max_episode_steps"]
    assert env.observation_space == stock.observation_space
    assert env.action_space == stock.action_space
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    obs2, reward, terminated, truncated, _ = env.step(env.action_space.sample())
    assert obs.shape == obs2.shape == env.observation_space.shape
    assert np.isfinite(reward) and not truncated


def _slide_along_slope(env: gym.Env, angle: float, seconds: float = 0.3) -> float:
    """Whole-body COM displacement along the uphill tangent on a frictionless floor."""
    u = env.unwrapped
    u.reset(seed=0)
    model, data = u.model, u.data
    model.geom_friction[:] = 0.0
    data.qvel[:] = 0.0
    t, _ = slope_axes(angle)
    mujoco.mj_forward(model, data)
    start = data.subtree_com[0] @ t
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    return float(data.subtree_com[0] @ t - start)


@pytest.mark.parametrize("env_id", IDS)
def test_the_floor_is_tilted(env_id):
    robot, angle = gym_ids.GYM_IDS[env_id]
    env = gym.make(env_id)
    u = env.unwrapped
    u.reset(seed=0)
    floor = SLOPED_ROBOTS[robot]["floor"]
    assert measured_slope_deg(u.model, u.data, floor) == pytest.approx(angle, abs=1e-3)
    rootx = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_JOINT, SLOPED_ROBOTS[robot]["slide_x"])
    axis = u.model.jnt_axis[rootx]  # rootx slides along the uphill tangent (XML: 1e-6)
    np.testing.assert_allclose(axis, slope_axes(angle)[0], atol=1e-6)
    # the dynamics: without friction the robot slides downhill at g sin(angle); sim_seconds is
    # simulated time (physics steps), not wall-clock time: this checks the slope, not speed
    sim_seconds = 0.3
    expected = -0.5 * 9.81 * math.sin(math.radians(angle)) * sim_seconds**2
    assert _slide_along_slope(env, angle, sim_seconds) == pytest.approx(expected, rel=0.05)


def test_slope_deg_and_stock_kwargs_reach_the_env():
    flat = gym.make("firl/SlopedHopper-12-v0", slope_deg=0.0, forward_reward_weight=2.0)
    assert flat.unwrapped._forward_reward_weight == 2.0
    assert abs(_slide_along_slope(flat, 0.0)) < 1e-3  # flat: nothing slides (12 deg: 0.09 m)
    down = gym.make("firl/SlopedHopper-12-v0", slope_deg=-7.5).unwrapped
    down.reset(seed=0)
    assert measured_slope_deg(down.model, down.data) == pytest.approx(7.5, abs=1e-3)
    short = gym.make("firl/SlopedHopper-12-v0", max_episode_steps=5)
    short.reset(seed=0)
    for _ in range(5):
        *_, truncated, _ = short.step(np.zeros(3))
    assert truncated


def test_wind_pushes_along_the_slope_and_is_seeded():
    env = gym.make("firl/SlopedHopper-12-v0", wind={"mean": 20.0, "gust": 5.0})
    check_env(env, skip_render_check=True)  # with the wind wrapper: seeded resets repeat
    env.reset(seed=3)
    env.step(np.zeros(3))
    wrapper = env.get_wrapper_attr("root_id")
    force = env.unwrapped.data.xfrc_applied[wrapper, :3]
    t, _ = slope_axes(12.0)
    np.testing.assert_allclose(np.cross(force, t), 0.0, atol=1e-9)  # along the slope
    assert force @ t != 20.0  # the gust moves it
    steady = gym.make("firl/SlopedWalker2d-5-v0", wind=-10.0)
    steady.reset(seed=0)
    steady.step(np.zeros(6))
    root = steady.get_wrapper_attr("root_id")
    force = steady.unwrapped.data.xfrc_applied[root, :3]
    np.testing.assert_allclose(force, -10.0 * slope_axes(5.0)[0], atol=1e-12)
    assert gym.make(steady.spec).spec.kwargs["wind"] == -10.0  # the spec rebuilds it


@pytest.mark.parametrize(
    "kwargs, error, words",
    [
        ({"slope_deg": 60.0}, ValueError, ["slope_deg", "60", "(-45, 45)"]),
        ({"slope_deg": "steep"}, TypeError, ["slope_deg", "'steep'", "number of degrees"]),
        ({"slop_deg": 5.0}, TypeError, ["slop_deg=5.0", "Did you mean 'slope_deg'"]),
        ({"xml_file": "mine.xml"}, TypeError, ["xml_file='mine.xml'", "slope_deg=", "Hopper-v5"]),
        ({"wind": {"meen": 1.0}}, ValueError, ["meen", "'mean', 'gust', 'tau'"]),
        ({"wind": {"gust": -1.0}}, ValueError, ["gust=-1.0", ">= 0"]),
    ],
)
def test_bad_kwargs_say_which_and_how_to_fix(kwargs, error, words):
    with pytest.raises(error) as info:
        gym.make("firl/SlopedHopper-12-v0", **kwargs)
    for word in words:
        assert word in str(info.value), (word, str(info.value))


def test_unknown_id_suggests_the_registered_one():
    with pytest.raises(gym.error.NameNotFound, match="SlopedHopper-12"):
        gym.make("firl/SlopedHopper-13-v0")


def test_a_fresh_process_builds_an_id_through_the_module_prefix():
    """gymnasium 1.x has no plugin discovery: ``"module:id"`` imports the registering module."""
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('firl_torchrl.envs.gym_ids:firl/SlopedHopper-12-v0')\n"
        "env.reset(seed=0); env.step(env.action_space.sample())\n"
        "print(type(env.unwrapped).__name__, env.spec.id)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["HopperEnv", "firl/SlopedHopper-12-v0"]
