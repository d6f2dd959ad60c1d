"""FinslerTransform and MujocoKinematics held to TorchRL's bar for transforms (DESIGN.md)."""

from __future__ import annotations

import functools

import mujoco
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.envs import (
    Compose,
    DMControlEnv,
    DoubleToFloat,
    GymEnv,
    ParallelEnv,
    SerialEnv,
    TransformedEnv,
)
from torchrl.envs.utils import check_env_specs

from firl_torchrl import FinslerTransform, MujocoKinematics, keys
from firl_torchrl.geometry import finsler_cost
from firl_torchrl.transforms import mujoco_handles

WEIGHTS = dict(w_energy=0.7, w_drift=2.0, w_friction=0.3, beta=1.5, lam=0.8)


def make_hopper(finsler: bool = True, **kin) -> TransformedEnv:
    """A worker env: physics keys and (optionally) the cost computed inside the worker."""
    ts = [DoubleToFloat(), MujocoKinematics(**kin)]
    if finsler:
        ts.append(FinslerTransform(**WEIGHTS))
    return TransformedEnv(GymEnv("Hopper-v5"), Compose(*ts))


def physics_td(batch, nv=4, seed=0) -> TensorDict:
    """A hand-built TensorDict holding the physics keys (SPD mass matrices, unit vectors)."""
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(*batch, nv, nv, generator=g)
    n = torch.nn.functional.normalize(
        torch.randn(*batch, 3, generator=g) + 3 * torch.eye(3)[2], dim=-1
    )
    return TensorDict(
        {
            keys.QVEL: torch.randn(*batch, nv, generator=g),
            keys.MASS_MATRIX: a @ a.transpose(-1, -2) + torch.eye(nv),
            keys.BODY_LINVEL: torch.randn(*batch, 3, generator=g),
            keys.UP: torch.nn.functional.normalize(torch.randn(*batch, 3, generator=g), dim=-1),
            keys.NORMAL: n,
            keys.HEADING: torch.randn(*batch, 3, generator=g),
        },
        batch_size=batch,
    )


def reference(td: TensorDict, **w) -> torch.Tensor:
    return finsler_cost(
        td[keys.QVEL],
        td[keys.BODY_LINVEL],
        td[keys.UP],
        td[keys.NORMAL],
        td[keys.HEADING],
        td[keys.MASS_MATRIX],
        **w,
    ).unsqueeze(-1)


# --------------------------------------------------------------------------- env specs
def test_check_env_specs_single_gym():
    env = make_hopper()
    check_env_specs(env)
    td = env.rollout(5)
    for level in (td, td["next"]):
        assert level["finsler_cost"].shape == (5, 1)
        assert level["finsler_cost"].dtype == torch.float32
        assert level[keys.MASS_MATRIX].shape == (5, 6, 6)
    assert env.observation_spec["finsler_cost"].shape == (1,)


def test_check_env_specs_single_dm_control():
    env = TransformedEnv(
        DMControlEnv("walker", "walk"), Compose(MujocoKinematics(), FinslerTransform(**WEIGHTS))
    )
    check_env_specs(env)
    assert env.rollout(3)["next", keys.QVEL].shape == (3, 9)


def test_check_env_specs_serial_of_transformed():
    env = SerialEnv(2, make_hopper)
    try:
        check_env_specs(env)
        assert env.rollout(4)["next", "finsler_cost"].shape == (2, 4, 1)
    finally:
        env.close()


def test_check_env_specs_parallel_of_transformed():
    env = ParallelEnv(2, make_hopper)
    try:
        check_env_specs(env)
        assert env.rollout(4)["next", "finsler_cost"].shape == (2, 4, 1)
    finally:
        env.close()


@pytest.mark.parametrize("batched_cls", [SerialEnv, ParallelEnv])
def test_finsler_around_batched_env(batched_cls):
    """The pure-key transform works around a batched env whose workers carry the physics."""
    env = TransformedEnv(
        batched_cls(2, functools.partial(make_hopper, finsler=False)),
        FinslerTransform(**WEIGHTS),
    )
    try:
        check_env_specs(env)
        td = env.rollout(3)
        torch.testing.assert_close(td["next", "finsler_cost"], reference(td["next"], **WEIGHTS))
    finally:
        env.close()


@pytest.mark.parametrize("batched_cls", [SerialEnv, ParallelEnv])
def test_kinematics_around_batched_env_raises(batched_cls):
    base = batched_cls(2, functools.partial(GymEnv, "Hopper-v5"))
    try:
        with pytest.raises(RuntimeError, match="create_env_fn"):
            env = TransformedEnv(base, MujocoKinematics())
            env.observation_spec  # noqa: B018  (spec computation triggers the check)
    finally:
        base.close(raise_if_closed=False)


# --------------------------------------------------------------------------- pure-key use
@pytest.mark.parametrize("batch", [(), (4,), (6, 4)])
def test_hand_built_tensordict(batch):
    td = physics_td(batch)
    out = FinslerTransform(**WEIGHTS)(td.clone())
    assert out["finsler_cost"].shape == (*batch, 1)
    assert out["finsler_cost"].dtype == torch.float32
    torch.testing.assert_close(out["finsler_cost"], reference(td, **WEIGHTS))


@pytest.mark.parametrize("batch", [(), (4,), (6, 4)])
def test_inside_compose(batch):
    td = physics_td(batch, seed=1)
    out = Compose(FinslerTransform(**WEIGHTS))(td.clone())
    torch.testing.assert_close(out["finsler_cost"], reference(td, **WEIGHTS))


def test_before_a_module_in_sequential():
    td = physics_td((6, 4), seed=2)
    scale = TensorDictModule(lambda c: 2 * c, in_keys=["finsler_cost"], out_keys=["scaled"])
    out = torch.nn.Sequential(FinslerTransform(**WEIGHTS), scale)(td.clone())
    torch.testing.assert_close(out["scaled"], 2 * reference(td, **WEIGHTS))
    out2 = TensorDictSequential(FinslerTransform(**WEIGHTS), scale)(td.clone())
    torch.testing.assert_close(out2["scaled"], out["scaled"])


def test_velocity_only_fallback():
    """M = I and fixed vectors, for any env whose velocity key the user names."""
    vel = torch.tensor([[3.0, 4.0], [-3.0, 4.0]])
    t = FinslerTransform(velocity_key="v", up=(1.0, 0.0), normal=(0.0, 0.0), heading=(1.0, 0.0))
    out = t(TensorDict({"v": vel}, [2]))["finsler_cost"].squeeze(-1)
    # energy |v| = 5, drift [v_x]_+ = 3 / 0, friction |v_y| = 4
    torch.testing.assert_close(out, torch.tensor([12.0, 9.0]))
    with pytest.raises(ValueError, match="matching length"):
        FinslerTransform(velocity_key="v")(TensorDict({"v": vel}, [2]))


def test_velocity_only_on_a_physicsless_env():
    env = TransformedEnv(
        GymEnv("Pendulum-v1"),
        Compose(DoubleToFloat(), FinslerTransform(velocity_key="observation")),
    )
    check_env_specs(env)
    td = env.rollout(3)
    obs = td["next", "observation"]
    # M = I: energy |obs|; up = normal = +z: drift [obs_z]_+; heading +x: friction |obs_y|
    expected = obs.norm(dim=-1, keepdim=True) + torch.relu(obs[..., 2:3]) + obs[..., 1:2].abs()
    torch.testing.assert_close(td["next", "finsler_cost"], expected)


def _collect(env, n=40, seed=0, policy=None):
    """A seeded rollout that goes on through resets (the collector's behaviour)."""
    env.set_seed(seed)
    return env.rollout(n, policy, break_when_any_done=False)


@pytest.mark.parametrize("rb_cls", [ReplayBuffer, TensorDictReplayBuffer])
def test_replay_buffer_relabel_matches_online(rb_cls):
    """Stored transitions relabelled with new weights equal the online cost with those weights."""
    new = dict(w_energy=0.1, w_drift=5.0, w_friction=2.0, beta=0.5, lam=1.0)
    env_a = make_hopper()
    data = _collect(env_a)
    actions = data["action"]
    # the same trajectory online with the new weights (same seed, same actions)
    env_b = TransformedEnv(
        GymEnv("Hopper-v5"),
        Compose(DoubleToFloat(), MujocoKinematics(), FinslerTransform(**new, reward_coef=0.2)),
    )
    replay = iter(actions)

    def policy(td):
        return td.set("action", next(replay))

    replayed = _collect(env_b, policy=policy)
    assert torch.equal(replayed["next", "observation"], data["next", "observation"])
    online, online_reward = replayed["next", "finsler_cost"], replayed["next", "reward"]

    rb = rb_cls(storage=LazyTensorStorage(100), batch_size=16)
    rb.extend(data)
    rb.append_transform(FinslerTransform(**new, reward_coef=0.2))
    sample = rb.sample()
    # the sampler draws indices at random: find each sampled transition in the rollout
    match = (sample["next", "observation"][:, None] == data["next", "observation"][None]).all(-1)
    order = match.float().argmax(-1)
    assert match.any(-1).all()
    torch.testing.assert_close(sample["next", "finsler_cost"], online[order], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(sample["next", "reward"], online_reward[order], rtol=1e-5, atol=1e-5)
    # relabelling twice is idempotent (the task reward is kept aside)
    again = FinslerTransform(**new, reward_coef=0.2)(sample.clone())
    torch.testing.assert_close(again["next", "reward"], sample["next", "reward"])


def test_reward_coef_shapes_reward():
    env = TransformedEnv(
        GymEnv("Hopper-v5"),
        Compose(MujocoKinematics(), FinslerTransform(**WEIGHTS, reward_coef=0.5)),
    )
    check_env_specs(env)
    td = env.rollout(5)
    nxt = td["next"]
    torch.testing.assert_close(nxt["reward"], nxt["task_reward"] - 0.5 * nxt["finsler_cost"])
    off = make_hopper().rollout(2)
    assert "task_reward" not in off["next"].keys()  # off by default


def test_state_dict_round_trip():
    a = FinslerTransform(**WEIGHTS)
    b = FinslerTransform()
    b.load_state_dict(a.state_dict())
    td = physics_td((4,), seed=5)
    torch.testing.assert_close(b(td.clone())["finsler_cost"], a(td.clone())["finsler_cost"])


# --------------------------------------------------------------------------- real physics
def independent_cost(m, d, root=1, floor=0, w=WEIGHTS) -> float:
    """F straight from model and data: a fresh MjData at the same state, mj_forward, numpy."""
    d2 = mujoco.MjData(m)
    d2.qpos[:], d2.qvel[:], d2.act[:] = d.qpos, d.qvel, d.act
    mujoco.mj_forward(m, d2)
    mass = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d2, mass)
    q = d2.qvel.copy()
    vel6 = np.zeros(6)
    mujoco.mj_objectVelocity(m, d2, mujoco.mjtObj.mjOBJ_BODY, root, vel6, 0)
    v = vel6[3:]
    n = d2.geom_xmat[floor].reshape(3, 3)[:, 2]
    a = -m.opt.gravity / np.linalg.norm(m.opt.gravity)
    up = a - a.dot(n) * n
    up = up / np.linalg.norm(up) if np.linalg.norm(up) > 1e-6 else np.zeros(3)
    h = d2.xmat[root].reshape(3, 3)[:, 0]
    h = h - h.dot(n) * n
    h = h / np.linalg.norm(h)
    vt = v - v.dot(n) * n
    vperp = vt - vt.dot(h) * h
    return (
        w["w_energy"] * np.sqrt(q @ mass @ q)
        + w["w_drift"] * w["beta"] * max(up.dot(v), 0.0)
        + w["w_friction"] * w["lam"] * np.linalg.norm(vperp)
    )


@pytest.mark.parametrize(
    "make",
    [
        lambda: GymEnv("Hopper-v5"),
        lambda: DMControlEnv("walker", "walk"),
    ],
    ids=["Hopper-v5", "dmc-walker"],
)
def test_cost_equals_independent_computation(make):
    env = TransformedEnv(make(), Compose(MujocoKinematics(), FinslerTransform(**WEIGHTS)))
    env.set_seed(0)
    td = env.reset()
    ((m, d),) = mujoco_handles(env.base_env)
    gaps = []
    for _ in range(25):
        td = env.rand_step(td)
        expected = independent_cost(m, d)
        got = td["next", "finsler_cost"].item()
        gaps.append(abs(got - expected) / max(1.0, abs(expected)))
        td = td["next"]
        if td["done"].any():
            td = env.reset()
    assert max(gaps) < 1e-4, gaps


def test_kinematics_does_not_change_the_physics():
    plain = TransformedEnv(GymEnv("Hopper-v5"), DoubleToFloat())
    with_kin = make_hopper()
    plain.set_seed(3)
    with_kin.set_seed(3)
    a = plain.reset()
    b = with_kin.reset()
    torch.manual_seed(0)
    for _ in range(30):
        act = plain.action_spec.rand()
        a["action"], b["action"] = act, act.clone()
        a, b = plain.step(a)["next"], with_kin.step(b)["next"]
        assert torch.equal(a["observation"], b["observation"])


def test_normal_noise_changes_cost_not_physics():
    clean, noisy = make_hopper(), make_hopper(normal_noise_deg=5.0, seed=1)
    clean.set_seed(0)
    noisy.set_seed(0)
    a, b = clean.reset(), noisy.reset()
    angles = []
    for _ in range(10):
        act = clean.action_spec.rand()
        a["action"], b["action"] = act, act.clone()
        a, b = clean.step(a)["next"], noisy.step(b)["next"]
        assert torch.equal(a["observation"], b["observation"])
        cos = (a[keys.NORMAL] * b[keys.NORMAL]).sum().clamp(-1, 1)
        angles.append(torch.rad2deg(torch.arccos(cos)).item())
        assert torch.allclose(b[keys.NORMAL].norm(), torch.tensor(1.0), atol=1e-5)
    assert 1.0 < np.mean(angles) < 15.0
    with pytest.raises(ValueError, match="normal_noise_deg"):
        MujocoKinematics(normal_noise_deg=-1.0)


def test_flat_ground_has_no_uphill():
    td = make_hopper().rollout(3)
    assert torch.equal(td["next", keys.UP], torch.zeros(3, 3))
    torch.testing.assert_close(td["next", keys.NORMAL], torch.tensor([[0.0, 0.0, 1.0]] * 3))


# --------------------------------------------------------------------------- bad input
def test_missing_key_names_mujoco_kinematics():
    env = TransformedEnv(GymEnv("Hopper-v5"), FinslerTransform())
    with pytest.raises(KeyError, match="MujocoKinematics"):
        env.rollout(2)
    with pytest.raises(KeyError, match="MujocoKinematics"):
        FinslerTransform()(TensorDict({}, []))


def test_non_finite_velocity_raises_naming_the_key():
    td = physics_td((4,))
    td[keys.QVEL][1, 0] = float("nan")
    with pytest.raises(ValueError, match="qvel.*non-finite"):
        FinslerTransform()(td)
    td = physics_td((4,))
    td[keys.BODY_LINVEL][0, 2] = float("inf")
    with pytest.raises(ValueError, match="body_linvel.*non-finite"):
        FinslerTransform()(td)


def test_bad_mass_matrix_raises():
    td = physics_td((4,))
    td[keys.MASS_MATRIX] = -td[keys.MASS_MATRIX]
    with pytest.raises(ValueError, match="not positive definite"):
        FinslerTransform()(td)
    td = physics_td((4,))
    td.set(keys.MASS_MATRIX, torch.eye(3).expand(4, 3, 3), inplace=False)
    with pytest.raises(ValueError, match="mass_matrix must have shape"):
        FinslerTransform()(td)


@pytest.mark.parametrize("name", ["w_energy", "w_drift", "w_friction", "beta", "lam"])
def test_negative_weights_raise(name):
    with pytest.raises(ValueError, match=name):
        FinslerTransform(**{name: -0.1})
    with pytest.raises(ValueError, match="reward_coef"):
        FinslerTransform(reward_coef=-1.0)


def test_kinematics_outside_an_env_raises():
    with pytest.raises(RuntimeError, match="FinslerTransform"):
        MujocoKinematics()(physics_td((2,)))
    with pytest.raises(RuntimeError, match="no MuJoCo state"):
        TransformedEnv(GymEnv("Pendulum-v1"), MujocoKinematics()).rollout(2)


def test_bad_root_body_raises():
    with pytest.raises(ValueError, match="root_body='nope'"):
        TransformedEnv(GymEnv("Hopper-v5"), MujocoKinematics(root_body="nope")).rollout(2)


def test_uphill_costs_more_than_downhill_on_a_sloped_hopper():
    """Same state and speed along the 12 deg slope: climbing pays the drift term, descending not."""
    from firl_torchrl.envs import make_env

    costs = {}
    for sign in (+1.0, -1.0):
        env = make_env("SlopedHopper-12", seed=0)
        env.append_transform(FinslerTransform())
        td = env.reset()
        for _, d in mujoco_handles(env.base_env):
            d.qvel[:] = 0.0
            d.qvel[0] = 2.0 * sign  # rootx slides along the slope (uphill for +)
        td["action"] = torch.zeros(env.action_spec.shape)
        nxt = env.step(td)["next"]
        costs[sign] = nxt["finsler_cost"].item()
        drift = (nxt[keys.BODY_LINVEL] * nxt[keys.UP]).sum(-1).item()
        assert (drift > 1.5) if sign > 0 else (drift < -1.5)
    # energy is symmetric, so the gap is the drift paid for climbing at ~2 m/s
    assert costs[1.0] - costs[-1.0] == pytest.approx(2.0, abs=0.3)


def test_no_inverse():
    """Neither transform has an inverse: inv() leaves the data untouched."""
    td = physics_td((4,), seed=7)
    out = FinslerTransform().inv(td.clone())
    assert set(out.keys(True, True)) == set(td.keys(True, True))
    assert (out == td).all()
    assert MujocoKinematics().in_keys_inv == []


def test_partial_reset_refreshes_only_reset_sims_with_identical_data():
    """Batched sims: a partial reset recomputes only the reset sims; the data is unchanged."""
    from firl_torchrl.envs import make_env

    fast, full = (make_env("SlopedHopper-12", num_envs=4, seed=0) for _ in range(2))
    kin_full = full.transform[0]
    kin_full._reset = lambda td, td_reset: kin_full._write(td_reset)  # always every sim
    rows_seen = []
    kin_fast = fast.transform[0]
    write = kin_fast._write

    def spy(td, rows=None, previous=None):
        rows_seen.append(rows)
        return write(td, rows, previous)

    kin_fast._write = spy
    torch.manual_seed(0)
    a = fast.rollout(120, break_when_any_done=False)
    torch.manual_seed(0)
    b = full.rollout(120, break_when_any_done=False)
    assert any(r is not None and len(r) < 4 for r in rows_seen), "no partial reset happened"
    assert a["next", "done"].any()
    for key in keys.PHYSICS_KEYS:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
        torch.testing.assert_close(a["next", key], b["next", key], rtol=0, atol=0)
