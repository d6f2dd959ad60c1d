"""DirectionalTerrain: specs, dynamics with hand-computed answers, slips, wind, noise, resets."""

from __future__ import annotations

import functools
import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs import SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from firl_torchrl import FinslerTransform, keys
from firl_torchrl.envs import TASK_FALL, TASK_SUCCESS
from firl_torchrl.envs.directional import DirectionalTerrain

# a calm, flat, frictionless variant where the motion can be computed by hand
CALM = dict(wind=0.0, gust_std=0.0, start_noise=0.0, slip_prob=0.0)
FLAT = dict(CALM, slope_deg=0.0, steep_deg=0.0, drag=0.0)


def constant_policy(action: tuple[float, float]) -> TensorDictModule:
    a = torch.tensor(action)

    def act(obs: torch.Tensor) -> torch.Tensor:
        return a.expand(*obs.shape[:-1], 2).clone()

    return TensorDictModule(act, in_keys=["observation"], out_keys=["action"])


@pytest.mark.parametrize("num_envs", [1, 7])
def test_check_env_specs(num_envs):
    env = DirectionalTerrain(num_envs=num_envs, seed=0)
    check_env_specs(env)
    td = env.rollout(5)
    assert td.batch_size == (num_envs, 5)
    assert td["observation"].dtype == torch.float32
    assert td["next", "reward"].dtype == torch.float32
    for key in keys.PHYSICS_KEYS:
        assert td["next", key].dtype == torch.float32
    assert td["next", keys.MASS_MATRIX].shape == (num_envs, 5, 2, 2)
    assert td["next", keys.QVEL].shape == (num_envs, 5, 2)


def test_check_env_specs_serial_and_finsler():
    make = functools.partial(DirectionalTerrain, num_envs=3, seed=0, horizon=4)
    env = SerialEnv(2, make)
    check_env_specs(env)
    td = env.rollout(9, break_when_any_done=False)
    assert td.batch_size == (2, 3, 9)
    assert td["next", "done"].sum() == 2 * 3 * 2  # horizon 4: done at steps 4 and 8
    check_env_specs(TransformedEnv(DirectionalTerrain(num_envs=4, seed=0), FinslerTransform()))


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="slip_prob"):
        DirectionalTerrain(slip_prob=1.5)
    with pytest.raises(ValueError, match="steep_deg"):
        DirectionalTerrain(slope_deg=12.0, steep_deg=5.0)
    with pytest.raises(ValueError, match="num_envs"):
        DirectionalTerrain(num_envs=0)
    with pytest.raises(ValueError, match="wind"):
        DirectionalTerrain(wind=(1.0, 2.0, 3.0))


def test_constant_force_on_flat_ground_matches_hand_computation():
    # semi-implicit Euler, m*a = F: v_k = k F dt / m, x_k = x_0 + dt^2 F/m k(k+1)/2
    f, m, dt, k = 3.0, 2.0, 0.05, 6
    env = DirectionalTerrain(num_envs=2, seed=0, mass=m, max_force=f, dt=dt, **FLAT)
    td = env.rollout(k, constant_policy((1.0, -0.5)))
    pos = td["next", keys.ROOT_POS][:, -1]
    expect_x = dt * dt * f / m * k * (k + 1) / 2
    expect_y = -0.5 * expect_x
    torch.testing.assert_close(pos[:, 0], torch.full((2,), expect_x))
    torch.testing.assert_close(pos[:, 1], torch.full((2,), expect_y))
    assert (pos[:, 2] == 0).all()
    vel = td["next", keys.QVEL][:, -1]
    torch.testing.assert_close(
        vel, torch.tensor([k * f * dt / m, -0.5 * k * f * dt / m]).expand(2, 2)
    )
    # power = sum_j |tau_j qvel_j| = F v_x + (F/2) |v_y|
    v = k * f * dt / m
    torch.testing.assert_close(
        td["next", keys.POWER][:, -1, 0], torch.full((2,), f * v + 0.5 * f * 0.5 * v)
    )
    # flat ground: normal force m g, normal +z, up zero (MujocoKinematics convention)
    torch.testing.assert_close(td["next", keys.CONTACT_FORCE][..., 0], torch.full((2, k), m * 9.81))
    torch.testing.assert_close(
        td["next", keys.NORMAL], torch.tensor([0.0, 0.0, 1.0]).expand(2, k, 3)
    )
    assert (td["next", keys.UP] == 0).all()
    # reward: progress towards the goal minus the control cost
    d0 = torch.linalg.vector_norm(td["observation"][:, :, 4:6], dim=-1)
    d1 = torch.linalg.vector_norm(td["next", "observation"][:, :, 4:6], dim=-1)
    torch.testing.assert_close(td["next", "reward"][..., 0], (d0 - d1) - 0.01 * 1.25)


def test_physics_keys_geometry_on_the_slope():
    env = DirectionalTerrain(num_envs=64, seed=1, start_noise=2.0, start=(4.0, 1.2))
    td = env.rollout(20)["next"]
    n, up, h = td[keys.NORMAL], td[keys.UP], td[keys.HEADING]
    v = td[keys.BODY_LINVEL]
    ones = torch.ones(n.shape[:-1])
    torch.testing.assert_close(n.norm(dim=-1), ones)
    torch.testing.assert_close(up.norm(dim=-1), ones)
    torch.testing.assert_close(h.norm(dim=-1), ones)
    zero = torch.zeros(n.shape[:-1])
    torch.testing.assert_close((n * up).sum(-1), zero, atol=1e-6, rtol=0)
    torch.testing.assert_close((n * h).sum(-1), zero, atol=1e-6, rtol=0)
    torch.testing.assert_close((n * v).sum(-1), zero, atol=1e-5, rtol=0)  # motion is tangent
    assert (up[..., 2] > 0).all()  # uphill climbs
    # the mass matrix is the surface metric m diag(1, 1 + h'^2), SPD
    y = td[keys.ROOT_POS][..., 1]
    dh, _ = env.gradient(y)
    mm = td[keys.MASS_MATRIX]
    torch.testing.assert_close(mm[..., 1, 1], 1.0 + dh * dh)
    assert (mm[..., 0, 1] == 0).all() and (mm[..., 0, 0] == 1.0).all()
    # the slope angle measured from the normal is 12 deg below, steep_deg above the bend
    angle = torch.rad2deg(torch.acos(n[..., 2]))
    torch.testing.assert_close(angle, torch.rad2deg(env.slope_angle(y)), atol=1e-3, rtol=0)
    low = DirectionalTerrain(num_envs=1, seed=0, start=(0.0, -3.0), **CALM)
    n_low = low.reset()[keys.NORMAL][0]
    assert abs(math.degrees(math.acos(n_low[2].item())) - 12.0) < 0.1
    high = DirectionalTerrain(num_envs=1, seed=0, start=(0.0, 3.0), **CALM)
    n_high = high.reset()[keys.NORMAL][0]
    assert abs(math.degrees(math.acos(n_high[2].item())) - 26.0) < 0.1


def test_uphill_drift_positive_downhill_zero():
    drift = FinslerTransform(w_energy=0.0, w_drift=1.0, w_friction=0.0)
    costs = {}
    for name, action in (("up", (0.0, 1.0)), ("down", (0.0, -1.0))):
        env = TransformedEnv(DirectionalTerrain(num_envs=4, seed=0, **CALM), drift.clone())
        td = env.rollout(10, constant_policy(action))
        costs[name] = td["next", "finsler_cost"]
        vy = td["next", keys.QVEL][..., 1]
        assert (vy > 0).all() if name == "up" else (vy < 0).all()
    assert (costs["up"] > 0).all()
    assert (costs["down"] == 0).all()


def test_slip_frequency_matches_the_binomial():
    # the whole plane is slippery: each robot falls at the first step with probability p
    n, p = 4096, 0.05
    env = DirectionalTerrain(num_envs=n, seed=123, slip_radius=1e3, slip_prob=p)
    td = env.rollout(1, constant_policy((0.0, 0.0)))
    falls = td["next"][TASK_FALL].sum().item()
    std = math.sqrt(n * p * (1 - p))
    assert abs(falls - n * p) < 4 * std, (falls, n * p, std)
    fell = td["next"][TASK_FALL]
    assert (td["next", "terminated"][fell]).all() and not td["next", "truncated"][fell].any()
    assert not td["next"][TASK_SUCCESS][fell].any()
    # survival over k steps is geometric: (1 - p)^k, from per-env episode lengths
    k = 10
    td = DirectionalTerrain(num_envs=n, seed=7, slip_radius=1e3, slip_prob=p).rollout(
        k, constant_policy((0.0, 0.0)), break_when_any_done=False
    )
    first = td["next"][TASK_FALL][..., 0].float().argmax(-1)
    any_fall = td["next"][TASK_FALL][..., 0].any(-1)
    survived = (~any_fall).sum().item()
    q = (1 - p) ** k
    assert abs(survived - n * q) < 4 * math.sqrt(n * q * (1 - q))
    assert first[any_fall].max() < k


def test_no_slip_outside_the_zone_and_impact_spike():
    far = DirectionalTerrain(num_envs=256, seed=0, slip_prob=1.0, slip_center=(50.0, 50.0))
    td = far.rollout(30, constant_policy((0.3, 0.3)), break_when_any_done=False)
    assert not td["next"][TASK_FALL].any()
    # slip_prob=1 inside the zone: the fall happens at step 1 with the impact spike
    m, f, dt, tau = 1.0, 4.0, 0.05, 0.02
    env = DirectionalTerrain(
        num_envs=3,
        seed=0,
        slip_radius=1e3,
        mass=m,
        max_force=f,
        dt=dt,
        impact_time=tau,
        **dict(FLAT, slip_prob=1.0),
    )
    td = env.rollout(1, constant_policy((1.0, 0.0)))
    assert td["next"][TASK_FALL].all() and td["next", "terminated"].all()
    speed = f * dt / m
    torch.testing.assert_close(
        td["next", keys.CONTACT_FORCE][..., 0], torch.full((3, 1), m * 9.81 + m * speed / tau)
    )


def test_goal_success_and_horizon_truncation():
    env = DirectionalTerrain(num_envs=2, seed=0, start=(7.5, 0.0), **CALM)
    td = env.rollout(50, constant_policy((1.0, 0.35)))
    last = td["next"][:, -1]
    assert last["terminated"].all() and last[TASK_SUCCESS].all() and not last["truncated"].any()
    dist = torch.linalg.vector_norm(last["observation"][:, 4:6], dim=-1)
    assert (dist < env.goal_radius).all()
    assert (last["reward"][:, 0] > env.goal_bonus - 0.1).all()
    env = DirectionalTerrain(num_envs=2, seed=0, horizon=3, **CALM)
    td = env.rollout(10, constant_policy((0.0, 0.0)))
    assert td.shape == (2, 3)
    assert td["next", "truncated"][:, -1].all() and not td["next", "terminated"].any()
    assert not td["next", "done"][:, :-1].any()


def test_partial_reset_resets_only_masked_envs():
    env = DirectionalTerrain(num_envs=3, seed=0, **CALM)
    td = env.reset()
    for _ in range(5):
        td = env.step(constant_policy((1.0, 0.0))(td))["next"]
    before = env.position
    reset = torch.tensor([[True], [False], [True]])
    out = env.reset(TensorDict({"_reset": reset}, [3]))
    after = env.position
    torch.testing.assert_close(after[1], before[1])
    torch.testing.assert_close(after[[0, 2]], torch.tensor([[0.0, 0.0], [0.0, 0.0]]))
    assert not out["done"].any()
    # auto-reset inside a rollout: after each done the next root observation is a fresh start
    env = DirectionalTerrain(num_envs=4, seed=0, horizon=3, **CALM)
    td = env.rollout(7, constant_policy((1.0, 1.0)), break_when_any_done=False)
    assert (td["observation"][:, [0, 3, 6], :4] == 0).all()
    assert (td["observation"][:, [1, 2, 4, 5], 2] > 0).all()


def test_wind_changes_the_trajectory():
    trajectories = {}
    for wind in (0.0, 2.0, -2.0):
        kwargs = dict(CALM, wind=wind, slope_deg=0.0, steep_deg=0.0)
        env = DirectionalTerrain(num_envs=2, seed=0, **kwargs)
        trajectories[wind] = env.rollout(20, constant_policy((0.5, 0.0)))["next", keys.ROOT_POS]
    y_calm, y_up, y_down = (trajectories[w][:, -1, 1] for w in (0.0, 2.0, -2.0))
    assert (y_calm.abs() < 1e-6).all()
    assert (y_up > 0.1).all() and (y_down < -0.1).all()
    torch.testing.assert_close(y_up, -y_down)
    # gusts are random but seeded
    a = DirectionalTerrain(num_envs=2, seed=3, gust_std=1.0).rollout(
        10, constant_policy((0.0, 0.0))
    )
    b = DirectionalTerrain(num_envs=2, seed=3, gust_std=1.0).rollout(
        10, constant_policy((0.0, 0.0))
    )
    c = DirectionalTerrain(num_envs=2, seed=4, gust_std=1.0).rollout(
        10, constant_policy((0.0, 0.0))
    )
    torch.testing.assert_close(a["next", keys.ROOT_POS], b["next", keys.ROOT_POS])
    assert not torch.allclose(a["next", keys.ROOT_POS], c["next", keys.ROOT_POS])


def test_normal_noise_changes_the_cost_not_the_physics():
    policy = constant_policy((0.8, 0.4))
    clean = TransformedEnv(DirectionalTerrain(num_envs=8, seed=5), FinslerTransform())
    noisy = TransformedEnv(
        DirectionalTerrain(num_envs=8, seed=5, normal_noise_deg=5.0), FinslerTransform()
    )
    a, b = clean.rollout(30, policy), noisy.rollout(30, policy)
    torch.testing.assert_close(a["next", keys.ROOT_POS], b["next", keys.ROOT_POS])
    torch.testing.assert_close(a["next", keys.QVEL], b["next", keys.QVEL])
    assert not torch.allclose(a["next", "finsler_cost"], b["next", "finsler_cost"])
    tilt = torch.rad2deg(
        torch.acos((a["next", keys.NORMAL] * b["next", keys.NORMAL]).sum(-1).clamp(-1, 1))
    )
    assert 1.0 < tilt.mean().item() < 10.0  # ~ sigma * sqrt(pi/2) for a 5 deg tilt std


def test_inside_a_collector():
    env = DirectionalTerrain(num_envs=16, seed=0, horizon=20)
    collector = Collector(env, policy=None, frames_per_batch=16 * 30, total_frames=16 * 60)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    batch = batches[0]
    assert batch.numel() == 16 * 30
    assert batch["next", "done"].sum() == 16  # one truncation per env within 30 steps
    assert batch["next", keys.POWER].shape[-1] == 1
