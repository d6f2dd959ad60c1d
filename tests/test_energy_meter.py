"""EnergyMeter: exact per-episode quantities on scripted episodes, resets, batched envs."""

from __future__ import annotations

import functools
import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs import Compose, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs, step_mdp

from firl_torchrl import FinslerTransform
from firl_torchrl.envs.directional import DirectionalTerrain
from firl_torchrl.transforms import EnergyMeter
from firl_torchrl.transforms.energy import (
    EPISODE_DISTANCE,
    EPISODE_ENERGY,
    EPISODE_FINSLER,
    EPISODE_LENGTH,
    EPISODE_PEAK_FORCE,
    env_dt,
)
from scripted_terrain import DT, FLAT, F, G, M


def push(num_envs: int = 2, horizon: int = 200, **kw) -> DirectionalTerrain:
    return DirectionalTerrain(num_envs=num_envs, seed=0, horizon=horizon, **dict(FLAT, **kw))


def forward_policy() -> TensorDictModule:
    def act(obs):
        out = torch.zeros(*obs.shape[:-1], 2)
        out[..., 0] = 1.0
        return out

    return TensorDictModule(act, in_keys=["observation"], out_keys=["action"])


def hand(k: int) -> dict[str, float]:
    """Energy, distance and Finsler cost after k steps of force F along +x from rest."""
    tri = k * (k + 1) / 2
    return {
        "energy": F * F * DT * DT / M * tri,  # sum_k F v_k dt
        "distance": DT * DT * F / M * tri,  # x_k - x_0
        "finsler": math.sqrt(M) * DT * (F * DT / M) * tri,  # sum_k sqrt(v M v) dt
    }


def test_scripted_episode_is_exact():
    k = 10
    env = TransformedEnv(
        push(horizon=k),
        Compose(FinslerTransform(w_energy=1.0, w_drift=0.0, w_friction=0.0), EnergyMeter()),
    )
    check_env_specs(env)
    td = env.rollout(k, forward_policy())
    last = td["next"][:, -1]
    want = hand(k)
    assert want["energy"] == pytest.approx(0.55) and want["distance"] == pytest.approx(0.275)
    torch.testing.assert_close(last[EPISODE_ENERGY][:, 0], torch.full((2,), want["energy"]))
    torch.testing.assert_close(last[EPISODE_DISTANCE][:, 0], torch.full((2,), want["distance"]))
    torch.testing.assert_close(last[EPISODE_FINSLER][:, 0], torch.full((2,), want["finsler"]))
    torch.testing.assert_close(last[EPISODE_PEAK_FORCE][:, 0], torch.full((2,), M * G))
    assert (last[EPISODE_LENGTH] == k).all()
    # the running values along the way
    for t in (1, 4):
        torch.testing.assert_close(
            td["next"][:, t - 1][EPISODE_ENERGY][:, 0], torch.full((2,), hand(t)["energy"])
        )


def test_known_fall_peak_force():
    # everywhere slippery with probability 1: the fall is at step 1, with the impact spike
    tau = 0.02
    env = TransformedEnv(
        push(slip_prob=1.0, slip_radius=1e3, impact_time=tau),
        Compose(FinslerTransform(), EnergyMeter()),
    )
    td = env.rollout(5, forward_policy())
    assert td.shape == (2, 1)
    v = F * DT / M
    last = td["next"][:, -1]
    torch.testing.assert_close(
        last[EPISODE_PEAK_FORCE][:, 0], torch.full((2,), M * G + M * v / tau)
    )
    torch.testing.assert_close(last[EPISODE_ENERGY][:, 0], torch.full((2,), F * v * DT))
    assert (last[EPISODE_LENGTH] == 1).all()


def test_values_reset_with_the_episode_and_offline_recompute_matches():
    env = TransformedEnv(push(horizon=4), Compose(FinslerTransform(), EnergyMeter()))
    td = env.rollout(10, forward_policy(), break_when_any_done=False)
    length = td["next"][EPISODE_LENGTH][0, :, 0]
    assert length.tolist() == [1, 2, 3, 4, 1, 2, 3, 4, 1, 2]
    energy = td["next"][EPISODE_ENERGY][0, :, 0]
    torch.testing.assert_close(energy[4:8], energy[0:4])
    # offline: recompute the same values from the stored trajectory
    stored = td.clone()
    for key in (EPISODE_ENERGY, EPISODE_DISTANCE, EPISODE_PEAK_FORCE, EPISODE_LENGTH):
        del stored["next", key]
    env.transform[-1](stored)
    for key in (
        EPISODE_ENERGY,
        EPISODE_DISTANCE,
        EPISODE_PEAK_FORCE,
        EPISODE_LENGTH,
        EPISODE_FINSLER,
    ):
        torch.testing.assert_close(stored["next", key], td["next", key])


@pytest.mark.parametrize("quantities", [("peak_contact_force",), ("energy", "length"), ()])
def test_a_subset_of_quantities_writes_only_those_with_the_same_values(quantities):
    full = TransformedEnv(push(horizon=4), Compose(FinslerTransform(), EnergyMeter()))
    part = TransformedEnv(
        push(horizon=4), Compose(FinslerTransform(), EnergyMeter(quantities=quantities))
    )
    check_env_specs(part)
    ref = full.rollout(10, forward_policy(), break_when_any_done=False)
    td = part.rollout(10, forward_policy(), break_when_any_done=False)
    names = {*quantities, "finsler_cost"}
    if "distance" not in quantities:
        assert set(td["next", "episode"].keys()) == names  # no start_pos / forward either
    for name in names:
        torch.testing.assert_close(td["next", "episode", name], ref["next", "episode", name])
    # the offline recomputation writes the same subset
    stored = td.clone()
    del stored["next", "episode"]
    part.transform[-1](stored)
    assert set(stored["next", "episode"].keys()) == names
    for name in names:
        torch.testing.assert_close(stored["next", "episode", name], ref["next", "episode", name])


def test_unknown_quantity_is_an_error_naming_the_choices():
    with pytest.raises(ValueError, match="quantities must be a sequence of names from"):
        EnergyMeter(quantities=("speed",))
    with pytest.raises(ValueError, match="quantities"):
        EnergyMeter(quantities="energy")


def test_partial_reset_keeps_the_others():
    env = TransformedEnv(push(num_envs=3), EnergyMeter())
    td = env.reset()
    policy = forward_policy()
    for _ in range(3):
        td = step_mdp(env.step(policy(td)))
    before = td[EPISODE_ENERGY].clone()
    td.set("_reset", torch.tensor([[True], [False], [True]]))
    out = env.reset(td)
    assert out[EPISODE_ENERGY][[0, 2]].eq(0).all()
    torch.testing.assert_close(out[EPISODE_ENERGY][1], before[1])
    assert out[EPISODE_LENGTH][:, 0].tolist() == [0, 3, 0]
    # the next step continues env 1 and restarts 0 and 2
    out = env.step(policy(out))["next"]
    assert out[EPISODE_LENGTH][:, 0].tolist() == [1, 4, 1]
    torch.testing.assert_close(out[EPISODE_ENERGY][0, 0], torch.tensor(hand(1)["energy"]))


def _metered(horizon: int = 5) -> TransformedEnv:
    return TransformedEnv(push(num_envs=2, horizon=horizon), EnergyMeter())


def test_inside_and_around_serial_env():
    inside = SerialEnv(2, _metered)
    check_env_specs(inside)
    td = inside.rollout(7, forward_policy(), break_when_any_done=False)
    assert td["next"][EPISODE_LENGTH][0, 0, :, 0].tolist() == [1, 2, 3, 4, 5, 1, 2]
    torch.testing.assert_close(
        td["next"][EPISODE_ENERGY][..., 4, 0], torch.full((2, 2), hand(5)["energy"])
    )
    around = TransformedEnv(
        SerialEnv(2, functools.partial(push, num_envs=2, horizon=5)), EnergyMeter(dt=DT)
    )
    check_env_specs(around)
    td2 = around.rollout(7, forward_policy(), break_when_any_done=False)
    torch.testing.assert_close(td2["next"][EPISODE_ENERGY], td["next"][EPISODE_ENERGY])


def test_inside_parallel_env():
    env = ParallelEnv(2, _metered)
    try:
        check_env_specs(env)
        td = env.rollout(6, forward_policy(), break_when_any_done=False)
        assert td["next"][EPISODE_LENGTH][1, 1, :, 0].tolist() == [1, 2, 3, 4, 5, 1]
        torch.testing.assert_close(
            td["next"][EPISODE_DISTANCE][..., 4, 0], torch.full((2, 2), hand(5)["distance"])
        )
    finally:
        env.close()


def test_distance_projects_onto_the_slope_and_fixed_forward():
    # on the slope, x is a contour line: moving along +x is all forward distance
    env = TransformedEnv(
        DirectionalTerrain(num_envs=2, seed=0, wind=0.0, gust_std=0.0, start_noise=0.0),
        EnergyMeter(),
    )
    td = env.rollout(6, forward_policy())
    pos = td["next", "physics", "root_pos"][:, -1] - td["physics", "root_pos"][:, 0]
    torch.testing.assert_close(td["next"][EPISODE_DISTANCE][:, -1, 0], pos[:, 0])
    fixed = TransformedEnv(push(), EnergyMeter(forward=(0.0, -2.0, 0.0)))
    td = fixed.rollout(3, forward_policy())
    assert td["next"][EPISODE_DISTANCE].abs().max() < 1e-7  # moved along x only


def test_dt_resolution_and_errors():
    assert env_dt(push()) == DT
    with pytest.raises(ValueError, match="dt"):
        EnergyMeter(dt=-1.0)
    with pytest.raises(ValueError, match="forward"):
        EnergyMeter(forward="uphill")
    with pytest.raises(ValueError, match="dt="):
        _ = EnergyMeter().dt  # no parent to read it from
    meter = EnergyMeter(dt=0.1)
    td = TensorDict({"observation": torch.zeros(2, 3)}, [2])
    with pytest.raises(KeyError, match="physics"):
        meter._reset(None, td)
