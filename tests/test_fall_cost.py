"""``task.fall_cost``: the shaping methods also pay ``cost_coef / dt * fall_penalty`` per fall."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from firl_torchrl import keys
from firl_torchrl.recipes.config import compose
from firl_torchrl.recipes.graph import make_env_factory
from firl_torchrl.transforms import FallCost


def _drive(env, action, steps: int = 200):
    act = torch.tensor(action).expand(*env.batch_size, 2)

    def policy(td):
        td["action"] = act.clone()
        return td

    torch.manual_seed(0)
    return env.rollout(steps, policy, break_when_any_done=False)["next"]


def test_fall_cost_transform_subtracts_coef_at_falls_only():
    td = TensorDict(
        {"reward": torch.tensor([[1.0], [0.5]]), "task": {"fall": torch.tensor([[True], [False]])}},
        [2],
    )
    out = FallCost(2.5)._call(td)
    torch.testing.assert_close(out["reward"], torch.tensor([[-1.5], [0.5]]))


@pytest.mark.parametrize("coef", [-1.0, "1"])
def test_fall_cost_rejects_bad_coef(coef):
    with pytest.raises(ValueError, match="coef"):
        FallCost(coef)


def test_fall_cost_missing_flag_names_the_option():
    with pytest.raises(KeyError, match="fall_cost"):
        FallCost(1.0)._call(TensorDict({"reward": torch.zeros(2, 1)}, [2]))


def test_recipe_fall_cost_matches_the_evaluation_episode_cost():
    """reward = task_reward - cost_coef / dt * (F dt + fall_penalty * fall), per step."""
    overrides = ["task=DirectionalTerrain-contour", "method=firl", "task.num_envs=16"]
    cfg = compose([*overrides, "task.fall_cost=true"])
    env = make_env_factory(cfg, 0)()
    dt, coef, pen = env.base_env.dt, float(cfg.task.cost_coef), float(cfg.task.fall_penalty)
    nxt = _drive(env, [1.0, 0.0])  # straight through the slip zone: some fall
    fall = nxt[keys.TASK_FALL]
    assert fall.any()
    step_cost = nxt[keys.FINSLER_COST] * dt + pen * fall.float()
    torch.testing.assert_close(
        nxt["reward"], nxt[keys.TASK_REWARD] - coef / dt * step_cost, rtol=0, atol=1e-5
    )
    # off by default: the shaping is the Finsler cost alone
    env = make_env_factory(compose(overrides), 0)()
    nxt = _drive(env, [1.0, 0.0])
    torch.testing.assert_close(
        nxt["reward"], nxt[keys.TASK_REWARD] - coef * nxt[keys.FINSLER_COST], rtol=0, atol=1e-5
    )


def test_recipe_fall_cost_leaves_unshaped_methods_alone():
    cfg = compose(["task=DirectionalTerrain", "method=ppo", "task.fall_cost=true"])
    env = make_env_factory(cfg, 0)()
    assert not any(isinstance(t, FallCost) for t in env.transform)
