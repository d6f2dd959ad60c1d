"""TabularMDP / TabularEnv: specs, seeding, Monte-Carlo vs exact values, the toy MDPs' exact
numbers, bad input."""

from __future__ import annotations

import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import check_env_specs

from firl_torchrl import keys
from firl_torchrl.envs.tabular import TABULAR_STATE, TabularEnv
from firl_torchrl.exact import TabularMDP, corridor, three_state_example


@pytest.mark.parametrize("num_envs", [1, 8])
@pytest.mark.parametrize("make", [three_state_example, corridor])
def test_check_env_specs(make, num_envs):
    env = TabularEnv(make(), num_envs=num_envs, seed=0)
    check_env_specs(env, seed=0)
    td = env.rollout(25, break_when_any_done=False)
    assert td["action"].shape == (num_envs, 25) and td["action"].dtype == torch.int64
    assert td["next", "reward"].shape == (num_envs, 25, 1)
    assert td["next", keys.TASK_FALL].dtype == torch.bool
    # every terminated step is a success or a fall in these MDPs
    term = td["next", "terminated"]
    assert torch.equal(term, td["next", keys.TASK_FALL] | td["next", keys.TASK_SUCCESS])


def test_seeding_is_deterministic():
    def run(seed):
        env = TabularEnv(corridor(hazard=0.2), num_envs=8, seed=seed)
        torch.manual_seed(0)  # the random actions of rollout() come from the global generator
        return env.rollout(30, break_when_any_done=False)

    a, b, c = run(3), run(3), run(4)
    assert torch.equal(a["next", TABULAR_STATE], b["next", TABULAR_STATE])
    assert torch.equal(a["action"], b["action"])
    assert torch.equal(a["action"], c["action"])  # same actions, other slips and starts
    assert not torch.equal(a["next", TABULAR_STATE], c["next", TABULAR_STATE])


def test_partial_reset_and_truncation():
    env = TabularEnv(corridor(), num_envs=4, horizon=3, seed=0)
    td = env.reset()
    td["action"] = torch.ones(4, dtype=torch.long)  # side path: 11 safe steps
    for _ in range(3):
        td = env.step(td)["next"].clone()
        td["action"] = torch.ones(4, dtype=torch.long)
    assert td["truncated"].all() and not td["terminated"].any()
    td["_reset"] = torch.tensor([True, False, True, False]).unsqueeze(-1)
    out = env.reset(td)
    assert out[TABULAR_STATE].tolist() == [0, 13, 0, 13]


def test_monte_carlo_mean_return_matches_exact_policy_evaluation():
    """A fixed policy's mean return through the TorchRL env vs the exact alpha=1 value."""
    mdp = corridor(hazard=0.05)
    gamma = 0.99
    policy = torch.zeros(mdp.num_states, dtype=torch.long)  # the corridor
    # the policy's own alpha=1 fixed point (exact policy evaluation, infinite horizon)
    exact = mdp.evaluate(policy, gamma, episodes=1, alpha=1.0)["nested_value"]
    # cross-check by hand: sum_t gamma^t (1-h)^t over the 10 corridor steps and the fork
    by_hand = 1.0 + sum(gamma ** (t + 1) * 0.95**t for t in range(10))
    assert exact == pytest.approx(by_hand, abs=1e-8)
    n = 4096
    env = TabularEnv(mdp, num_envs=n, seed=1)
    actor = TensorDictModule(lambda s: policy[s], in_keys=[TABULAR_STATE], out_keys=["action"])
    td = env.rollout(40, policy=actor, break_when_all_done=True, break_when_any_done=False)
    rew = td["next", "reward"].squeeze(-1).double()
    alive = torch.ones(n, dtype=torch.bool)
    ret = torch.zeros(n, dtype=torch.float64)
    done = td["next", "done"].squeeze(-1)
    for t in range(rew.shape[1]):
        ret += torch.where(alive, gamma**t * rew[:, t], 0.0)
        alive &= ~done[:, t]
    assert not alive.any()
    se = ret.std().item() / n**0.5
    # 4 standard errors (about 0.08)
    assert abs(ret.mean().item() - exact) < 4 * se
    ev = mdp.evaluate(policy, gamma, episodes=n, seed=2)
    assert ev["mean_return"] == pytest.approx(exact, abs=1e-6)
    assert abs(ev["mc_mean_return"] - exact) < 4 * se


def test_three_state_example_exact_values():
    mdp = three_state_example()
    for gamma in (0.9, 0.99):
        mean = -mdp.solve(gamma, 1.0, tol=1e-12).q_values[0]
        cvar = -mdp.solve(gamma, 0.1, tol=1e-12).q_values[0]
        torch.testing.assert_close(mean, torch.tensor([9.49, 7.99], dtype=torch.float64))
        torch.testing.assert_close(cvar, torch.tensor([4.99, 7.99], dtype=torch.float64))
    assert mdp.solve(0.99, 1.0).policy[0].item() == 0  # risky
    assert mdp.solve(0.99, 0.1).policy[0].item() == 1  # safe
    ev = mdp.evaluate(torch.tensor([0, 0, 0, 0]), 0.99, alpha=0.1)
    assert ev["fall"] == pytest.approx(0.05)
    assert ev["mean_return"] == pytest.approx(9.49)
    assert ev["nested_value"] == pytest.approx(4.99)


def test_corridor_exact_values():
    mdp = corridor()
    gamma = 0.99
    mean, nested = mdp.solve(gamma, 1.0, tol=1e-11), mdp.solve(gamma, 0.1, tol=1e-11)
    torch.testing.assert_close(
        -mean.q_values[0], torch.tensor([10.0589, 9.9662], dtype=torch.float64), atol=1e-4, rtol=0
    )
    torch.testing.assert_close(
        -nested.q_values[0], torch.tensor([7.2185, 9.9662], dtype=torch.float64), atol=1e-4, rtol=0
    )
    assert mean.policy[0].item() == 0 and nested.policy[0].item() == 1
    assert -nested.value[1].item() == pytest.approx(6.2813, abs=1e-4)
    assert -corridor(hazard=0.0).solve(gamma, 0.1, tol=1e-11).value[1].item() == pytest.approx(
        9.5618, abs=1e-4
    )
    ev = mdp.evaluate(torch.zeros(mdp.num_states, dtype=torch.long), gamma)
    assert ev["fall"] == pytest.approx(1 - 0.99**10)


def test_terminal_reward_matches_monte_carlo_static_cvar():
    """Static CVaR (Monte-Carlo) of the three-state risky action vs its exact value 4.99."""
    ev = three_state_example().evaluate(torch.tensor([0, 0, 0, 0]), 0.99, episodes=200_000)
    assert ev["cvar_return"] == pytest.approx(4.99, abs=0.1)


def test_paths():
    mdp = corridor()
    assert mdp.most_likely_path(torch.ones(mdp.num_states, dtype=torch.long)) == [
        0,
        *range(11, 21),
        21,
    ]
    paths = mdp.rollout_paths(torch.zeros(mdp.num_states, dtype=torch.long), episodes=50, seed=0)
    assert all(p[0] == 0 and p[-1] in (21, 22) for p in paths)


def _kernel():
    ns = torch.zeros(2, 1, 1, dtype=torch.long)
    ns[0] = 1
    ns[1] = 1
    return ns, torch.ones(2, 1, 1), torch.zeros(2, 1)


def test_bad_input_names_the_parameter():
    ns, pr, rw = _kernel()
    ok = dict(next_states=ns, probs=pr, reward=rw, terminal=[1], start=torch.tensor([1.0, 0.0]))
    TabularMDP(**ok)
    for change, match in (
        ({"next_states": ns.float()}, "next_states"),
        ({"next_states": ns + 5}, "next_states"),
        ({"probs": pr * 0.5}, "probs"),
        ({"reward": torch.zeros(2, 2)}, "reward"),
        ({"start": torch.tensor([0.0, 1.0])}, "start"),
        ({"start": torch.tensor([0.5, 0.2])}, "start"),
        ({"terminal_reward": torch.tensor([1.0, 0.0])}, "terminal_reward"),
        ({"fall_states": [0]}, "fall_states"),
        ({"features": torch.zeros(3, 2)}, "features"),
    ):
        with pytest.raises(ValueError, match=match):
            TabularMDP(**{**ok, **change})
    mdp = TabularMDP(**ok)
    with pytest.raises(ValueError, match="gamma"):
        mdp.solve(1.0, 0.1)
    with pytest.raises(ValueError, match="alpha"):
        mdp.solve(0.9, 0.0)
    with pytest.raises(ValueError, match="policy"):
        mdp.evaluate(torch.tensor([0.5, 0.5]), 0.9)
    with pytest.raises(ValueError, match="num_envs"):
        TabularEnv(mdp, num_envs=0)
    with pytest.raises(ValueError, match="mdp"):
        TabularEnv("not an mdp")


def test_lattice_fall_mdp_arrives_or_falls_and_names_bad_layouts():
    import pytest

    from firl_torchrl.exact import lattice_fall_mdp, lattice_goal_and_start

    xy = torch.tensor([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], dtype=torch.float64)
    dist, goal, start = lattice_goal_and_start(xy, (2.0, 0.0), 0.5, (0.1, 0.0))
    assert dist.tolist() == [2.0, 1.0, 0.0] and goal.tolist() == [False, False, True]
    assert start == 0
    target = torch.tensor([[1], [2], [2]])
    p = torch.tensor([[0.1], [0.2], [0.0]], dtype=torch.float64)
    mdp = lattice_fall_mdp(
        xy,
        target,
        p,
        -torch.ones(3, 1, dtype=torch.float64),
        goal,
        start,
        (2.0, 0.0),
        goal_bonus=5.0,
        fall_penalty=3.0,
        info={"p": p},
        pad_fill={"p": 7.0},
    )
    # a move arrives or falls; the fallen state (3) is absorbing
    assert mdp.next_states[0, 0].tolist() == [1, 3] and mdp.next_states[3, 0, 0].item() == 3
    torch.testing.assert_close(mdp.probs[1, 0], torch.tensor([0.8, 0.2], dtype=torch.float64))
    assert mdp.info["p"][-1].item() == 7.0 and mdp.info["start_cell"] == 0
    assert mdp.terminal.tolist() == [False, False, True, True]
    assert mdp.terminal_reward.tolist() == [0.0, 0.0, 5.0, -3.0]
    assert torch.isnan(mdp.info["xy"][-1]).all()
    with pytest.raises(ValueError, match="goal_radius=0.1"):
        lattice_goal_and_start(xy, (2.5, 0.0), 0.1, (0.0, 0.0))
    with pytest.raises(ValueError, match="start cell lies inside"):
        lattice_goal_and_start(xy, (2.0, 0.0), 0.5, (2.0, 0.0))
