"""evaluate(), the episode metrics and the comparison tables, on episodes with known answers."""

from __future__ import annotations

import functools
import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from tensordict.nn.distributions import NormalParamExtractor
from torchrl.modules import ProbabilisticActor, TanhNormal

from firl_torchrl.envs.directional import DirectionalTerrain
from firl_torchrl.evaluation import (
    comparison_table,
    energy_per_metre,
    evaluate,
    summarize_episodes,
    to_csv,
    to_markdown,
)
from firl_torchrl.risk import cvar
from scripted_terrain import DT, FLAT, F, G, M

ENERGY_ONLY = dict(w_energy=1.0, w_drift=0.0, w_friction=0.0)


def flat_env(seed: int, num_envs: int = 4, horizon: int = 10, **kw) -> DirectionalTerrain:
    return DirectionalTerrain(num_envs=num_envs, seed=seed, horizon=horizon, **dict(FLAT, **kw))


def forward_policy() -> TensorDictModule:
    def act(obs):
        out = torch.zeros(*obs.shape[:-1], 2)
        out[..., 0] = 1.0
        return out

    return TensorDictModule(act, in_keys=["observation"], out_keys=["action"])


def test_scripted_episodes_exact_metrics():
    k = 10
    tri = k * (k + 1) / 2
    res = evaluate(
        forward_policy(),
        "flat-push",
        episodes=6,
        seeds=[0, 1],
        deterministic=True,
        env_factory=functools.partial(flat_env, horizon=k),
        finsler=ENERGY_ONLY,
    )
    assert res.batch_size == (2,) and res.get_non_tensor("task_id") == "flat-push"
    det = res["deterministic"]
    energy, dist = F * F * DT * DT / M * tri, DT * DT * F / M * tri
    fin = math.sqrt(M) * DT * (F * DT / M) * tri
    torch.testing.assert_close(det["energy"], torch.full((2,), energy))
    torch.testing.assert_close(det["energy_per_metre"], torch.full((2,), energy / dist))
    torch.testing.assert_close(det["cvar_cost"], torch.full((2,), fin))  # no falls
    torch.testing.assert_close(det["cvar_impact"], torch.full((2,), M * G))
    assert det["success_rate"].eq(0).all() and det["fall_rate"].eq(0).all()  # goal not reached
    eps = det["episodes"]
    assert eps.batch_size == (2, 6)
    assert eps["length"].eq(k).all()
    # 6 episodes over 4 slots: slots 0 and 1 run two, slots 2 and 3 one
    assert eps["slot"][0].tolist() == [0, 0, 1, 1, 2, 3]


def test_known_fall_costs_the_penalty():
    tau, penalty = 0.02, 7.5
    res = evaluate(
        forward_policy(),
        "slippery",
        episodes=5,
        seeds=3,
        deterministic=False,
        fall_penalty=penalty,
        env_factory=functools.partial(
            flat_env, slip_prob=1.0, slip_radius=1e3, impact_time=tau, num_envs=2
        ),
        finsler=ENERGY_ONLY,
    )
    sto = res["stochastic"]
    v = F * DT / M
    assert sto["fall_rate"].item() == 1.0 and sto["success_rate"].item() == 0.0
    torch.testing.assert_close(sto["cvar_cost"], torch.tensor([math.sqrt(M) * v * DT + penalty]))
    torch.testing.assert_close(sto["cvar_impact"], torch.tensor([M * G + M * v / tau]))
    torch.testing.assert_close(sto["energy"], torch.tensor([F * v * DT]))
    assert sto["episodes", "length"].eq(1).all()


def test_success_is_counted_when_the_goal_is_reached():
    res = evaluate(
        forward_policy(),
        "reach",
        episodes=4,
        seeds=[0],
        deterministic=True,
        env_factory=functools.partial(flat_env, start=(7.0, 0.0), horizon=60),
    )
    assert res["deterministic", "success_rate"].item() == 1.0
    assert res["deterministic", "fall_rate"].item() == 0.0


def test_deterministic_and_stochastic_modes_differ_as_torchrl_defines_them():
    net = TensorDictModule(
        torch.nn.Sequential(torch.nn.Linear(8, 4), NormalParamExtractor()),
        in_keys=["observation"],
        out_keys=["loc", "scale"],
    )
    torch.nn.init.zeros_(net.module[0].weight)
    with torch.no_grad():
        net.module[0].bias.copy_(torch.tensor([0.0, 0.0, 1.0, 1.0]))
    actor = ProbabilisticActor(
        net, in_keys=["loc", "scale"], distribution_class=TanhNormal, return_log_prob=False
    )
    res = evaluate(
        actor,
        "actor",
        episodes=4,
        seeds=[0],
        deterministic="both",
        env_factory=functools.partial(flat_env, horizon=5),
    )
    det = res["deterministic", "episodes", "energy"]
    sto = res["stochastic", "episodes", "energy"]
    # the deterministic action is tanh(0) = 0: no force, no energy; sampling pushes
    assert det.abs().max() == 0
    assert (sto > 0).all()
    # both modes are reproducible given the seed
    again = evaluate(
        actor,
        "actor",
        episodes=4,
        seeds=[0],
        deterministic=False,
        env_factory=functools.partial(flat_env, horizon=5),
    )
    torch.testing.assert_close(again["stochastic", "episodes", "energy"], sto)


def test_through_the_registry():
    res = evaluate(
        None,
        "DirectionalTerrain",
        episodes=4,
        seeds=[0, 1],
        num_envs=4,
        env_kwargs={"horizon": 100},
    )
    for mode in ("deterministic", "stochastic"):
        m = res[mode]
        assert m["success_rate"].shape == (2,)
        assert (m["cvar_cost"] >= m["episodes", "cost"].mean(-1) - 1e-5).all()
        assert (m["cvar_impact"] >= m["peak_contact_force"] - 1e-4).all()


def test_bad_arguments():
    with pytest.raises(ValueError, match="deterministic"):
        evaluate(None, "x", deterministic="sometimes", env_factory=flat_env)
    with pytest.raises(ValueError, match="fall_penalty"):
        evaluate(None, "x", episodes=1, fall_penalty=-1.0, env_factory=flat_env)
    with pytest.raises(ValueError, match="unknown task_id"):
        evaluate(None, "NoSuchTask", episodes=1)


def _episodes(cost, fall, energy, distance, peak):
    n = len(cost)
    return TensorDict(
        {
            "success": ~torch.tensor(fall),
            "fall": torch.tensor(fall),
            "energy": torch.tensor(energy),
            "distance": torch.tensor(distance),
            "peak_contact_force": torch.tensor(peak),
            "finsler_cost": torch.tensor(cost),
            "length": torch.full((n,), 10),
            "return": torch.zeros(n),
        },
        [n],
    )


def test_summarize_hand_computed():
    eps = _episodes(
        cost=[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 0.5],
        fall=[False] * 9 + [True],
        energy=[2.0] * 10,
        distance=[1.0] * 9 + [-1.0],
        peak=[10.0] * 9 + [100.0],
    )
    m = summarize_episodes(eps, fall_penalty=20.0, alpha=0.1)
    assert m["fall_rate"].item() == pytest.approx(0.1)
    assert m["cvar_cost"].item() == pytest.approx(20.5)  # the fallen episode is the worst 10%
    assert m["cvar_impact"].item() == pytest.approx(100.0)
    assert m["energy_per_metre"].item() == pytest.approx(20.0 / 8.0)
    m = summarize_episodes(eps, fall_penalty=0.0, alpha=0.2)
    assert m["cvar_cost"].item() == pytest.approx(8.5)  # mean of 9 and 8
    assert math.isnan(energy_per_metre(torch.ones(3), torch.tensor([1.0, -1.0, 0.0])).item())


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(0.0, 100.0), min_size=1, max_size=40),
    st.floats(0.0, 50.0),
    st.sampled_from([0.05, 0.1, 0.25, 1.0]),
)
def test_summarize_cvar_is_the_upper_tail_of_episode_cost(costs, penalty, alpha):
    n = len(costs)
    fall = [i % 3 == 0 for i in range(n)]
    eps = _episodes(costs, fall, [1.0] * n, [1.0] * n, costs)
    m = summarize_episodes(eps, fall_penalty=penalty, alpha=alpha)
    total = torch.tensor(costs) + penalty * torch.tensor(fall, dtype=torch.float32)
    torch.testing.assert_close(m["cvar_cost"], cvar(total, alpha, tail="upper"))
    assert m["cvar_cost"].item() >= total.mean().item() - 1e-4
    assert m["cvar_cost"].item() <= total.max().item() + 1e-4


def _result(task, seeds, energy, epm=None):
    s = len(seeds)
    metrics = {
        "success_rate": torch.ones(s),
        "fall_rate": torch.zeros(s),
        "energy": torch.tensor(energy),
        "energy_per_metre": torch.tensor(epm if epm is not None else energy),
        "cvar_cost": torch.ones(s),
        "cvar_impact": torch.ones(s),
    }
    td = TensorDict({"seed": torch.tensor(seeds), "deterministic": TensorDict(metrics, [s])}, [s])
    td.set_non_tensor("task_id", task)
    return td


def test_comparison_table_normalises_per_task_and_seed():
    results = {
        "PPO": [_result("A", [0, 1], [10.0, 20.0]), _result("B", [0], [4.0])],
        "FiRL": [_result("A", [1, 0], [10.0, 8.0]), _result("B", [0], [3.0], epm=[2.0])],
    }
    rows = comparison_table(results, baseline="PPO")
    by = {(r["method"], r["task"]): r for r in rows}
    assert by["PPO", "A"]["energy_norm"] == 1.0
    # FiRL on A: seed 0 -> 8/10, seed 1 -> 10/20; mean 0.65
    assert by["FiRL", "A"]["energy_norm"] == pytest.approx(0.65)
    assert by["FiRL", "B"]["energy_norm"] == pytest.approx(0.75)
    assert by["FiRL", "B"]["energy_per_metre_norm"] == pytest.approx(0.5)
    per_seed = comparison_table(results, baseline="PPO", per_seed=True)
    assert [r["energy_norm"] for r in per_seed if r["method"] == "FiRL" and r["task"] == "A"] == [
        pytest.approx(0.8),
        pytest.approx(0.5),
    ]
    md = to_markdown(rows, columns=["method", "task", "energy_norm"])
    assert "| FiRL | A | 0.650 |" in md
    text = to_csv(rows, columns=["method", "task", "energy_norm"])
    assert text.splitlines()[0] == "method,task,energy_norm"
    with pytest.raises(KeyError, match="seeds"):
        comparison_table({"PPO": _result("A", [0], [1.0]), "X": _result("A", [5], [1.0])}, "PPO")
    with pytest.raises(KeyError, match="baseline"):
        comparison_table({"X": _result("A", [0], [1.0])}, "PPO")


def test_walking_to_the_goal_on_the_seeds_terrain_has_positive_distance_and_finite_energy_per_metre():
    # the seeds' goal lies uphill along +y: the evaluation measures distance along the
    # task's start-to-goal direction (SeedsTerrain.forward_direction), not world +x (which is
    # across this slope and gave distance ~0, energy/m = NaN)
    uphill = TensorDictModule(
        lambda obs: torch.tensor([0.0, 1.0]).expand(*obs.shape[:-1], 2).clone(),
        in_keys=["observation"],
        out_keys=["action"],
    )
    calm = dict(wind=0.0, gust_std=0.0, start_noise=0.0, terrain={"lam_max": 0.0})
    res = evaluate(
        uphill,
        "DirectionalTerrain",
        episodes=4,
        seeds=[0],
        deterministic=True,
        num_envs=4,
        env_kwargs=calm,
    )
    det = res["deterministic"]
    eps = det["episodes"]
    assert bool(eps["success"].all())
    # it ends in the goal disc 10 m uphill: 10 m +- the goal radius of progress
    from firl_torchrl.exact.terrain_lattice import TerrainLayout

    radius = TerrainLayout().goal_radius
    assert bool(((eps["distance"] - 10.0).abs() <= radius).all()), eps["distance"]
    epm = float(det["energy_per_metre"][0])
    assert math.isfinite(epm) and epm > 0
