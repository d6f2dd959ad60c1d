"""One rule for the shaping weight (issue 42 item 4): ``FinslerTransform(reward_coef="auto")``
and the recipes' ``task.cost_rule: auto`` hold the shaping at ``shaping_fraction`` of the task
reward's running scale (docs/notes/2026-12-25_auto-shaping.md)."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from torchrl.envs import SerialEnv
from torchrl.envs.utils import check_env_specs

from conftest import TINY
from firl_torchrl import FinslerTransform
from firl_torchrl.recipes import RecipeError, compose, graph, train
from firl_torchrl.transforms import auto_reward_coef

MUJOCO = ("SlopedHopper-12", "SlopedWalker2d-5-wind", "SlopedHalfCheetah-5-wind", "SpotRamp")


def _td(vel: torch.Tensor, reward: torch.Tensor) -> TensorDict:
    return TensorDict({"vel": vel, "reward": reward}, [vel.shape[0]])


def _auto(**kw) -> FinslerTransform:
    return FinslerTransform(velocity_key="vel", up=(1.0, 0.0, 0.0), reward_coef="auto", **kw)


# ------------------------------------------------------------------ the pure function
@settings(max_examples=50, deadline=None)
@given(
    r=st.floats(0.0, 1e3),
    f=st.floats(1e-3, 1e3),
    rho=st.floats(1e-3, 1.0),
    k=st.floats(1e-2, 1e2),
)
def test_coef_scales_with_the_reward_and_against_the_cost(r, f, rho, k):
    """``c(k S_r, S_F) = k c`` and ``c(S_r, k S_F) = c / k``: the shaping ``c S_F`` is
    ``rho S_r`` whatever the units of either."""
    c = auto_reward_coef(
        torch.tensor(r, dtype=torch.float64), torch.tensor(f, dtype=torch.float64), rho
    )
    torch.testing.assert_close(c * f, torch.tensor(rho * r, dtype=torch.float64))
    ck = auto_reward_coef(
        torch.tensor(k * r, dtype=torch.float64), torch.tensor(f, dtype=torch.float64), rho
    )
    torch.testing.assert_close(ck, k * c)
    cf = auto_reward_coef(
        torch.tensor(r, dtype=torch.float64), torch.tensor(k * f, dtype=torch.float64), rho
    )
    torch.testing.assert_close(cf, c / k)


def test_no_cost_no_coefficient():
    assert float(auto_reward_coef(torch.tensor(3.0), torch.tensor(0.0), 0.2)) == 0.0


# ------------------------------------------------------------------ the transform
def test_one_call_holds_the_shaping_at_the_fraction():
    """``scale_decay=0``: the running means are the call's own, so the mean shaping is
    exactly ``rho`` times the mean |task reward|."""
    torch.manual_seed(0)
    t = _auto(shaping_fraction=0.2, scale_decay=0.0)
    vel, r = torch.randn(64, 3), torch.randn(64, 1) * 3
    out = t(_td(vel, r))
    shaping = out["task_reward"] - out["reward"]
    torch.testing.assert_close(shaping.mean(), 0.2 * r.abs().mean())
    torch.testing.assert_close(out["shaping_coef"], t.shaping_coef.expand(64, 1))
    torch.testing.assert_close(out["task_reward"], r)


def test_running_means_follow_their_average():
    t = _auto(shaping_fraction=0.5, scale_decay=0.9)
    m_r = m_f = 0.0
    torch.manual_seed(1)
    for _ in range(5):
        vel, r = torch.randn(16, 3), torch.randn(16, 1)
        out = t(_td(vel, r))
        m_r = 0.9 * m_r + 0.1 * float(r.abs().mean())
        m_f = 0.9 * m_f + 0.1 * float(out["finsler_cost"].mean())
        assert float(t.reward_scale) == pytest.approx(m_r, rel=1e-5)
        assert float(t.cost_scale) == pytest.approx(m_f, rel=1e-5)
        torch.testing.assert_close(
            out["reward"], r - 0.5 * m_r / m_f * out["finsler_cost"], rtol=1e-5, atol=1e-6
        )


def test_state_dict_round_trip():
    t = _auto(scale_decay=0.5)
    t(_td(torch.randn(8, 3), torch.randn(8, 1)))
    u = _auto(scale_decay=0.5)
    u.load_state_dict(t.state_dict())
    for name in ("reward_scale", "cost_scale", "shaping_coef"):
        assert torch.equal(getattr(u, name), getattr(t, name))
    assert "reward_scale" not in FinslerTransform(velocity_key="vel").state_dict()


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"reward_coef": "automatic"}, "reward_coef"),
        ({"reward_coef": -1.0}, "reward_coef"),
        ({"reward_coef": "auto", "shaping_fraction": 0.0}, "shaping_fraction"),
        ({"reward_coef": "auto", "scale_decay": 1.0}, "scale_decay"),
    ],
)
def test_bad_arguments_name_themselves(kw, name):
    with pytest.raises(ValueError, match=name):
        FinslerTransform(velocity_key="vel", **kw)


# ------------------------------------------------------------------ the recipes
def test_the_mujoco_recipes_use_the_rule_and_directional_terrain_does_not():
    for task in MUJOCO:
        cfg = compose([f"task={task}"])
        assert (cfg.task.cost_rule, cfg.task.cost_fraction) == ("auto", 0.2)
    for task in ("DirectionalTerrain", "DirectionalTerrain-contour"):
        assert compose([f"task={task}"]).task.cost_rule == "fixed"


def test_training_env_specs_single_and_serial():
    """The real training env of ppo_finsler on SlopedHopper-12: specs hold with the
    coefficient key, and the reward is the task reward less ``c F`` at the logged ``c``."""
    cfg = compose(["method=ppo_finsler", "task=SlopedHopper-12", *TINY])
    make = graph.make_env_factory(cfg, 0)
    env = make()
    check_env_specs(env, seed=0)
    td = env.rollout(20)
    nxt = td["next"]
    expected = nxt["task_reward"] - nxt["shaping_coef"] * nxt["finsler_cost"]
    torch.testing.assert_close(nxt["reward"], expected)
    assert float(nxt["shaping_coef"][-1].mean()) > 0
    env.close()
    serial = SerialEnv(2, make)
    check_env_specs(serial, seed=0)
    serial.close()


def test_bad_rule_and_fall_cost_are_refused():
    cfg = compose(["method=ppo_finsler", "task=SlopedHopper-12", "task.cost_rule=adaptive", *TINY])
    with pytest.raises(RecipeError, match="task.cost_rule"):
        graph.make_env_factory(cfg, 0)
    cfg = compose(["method=ppo_finsler", "task=SlopedHopper-12", "task.fall_cost=true", *TINY])
    with pytest.raises(RecipeError, match="task.fall_cost"):
        graph.make_env_factory(cfg, 0)


def test_the_loop_logs_the_coefficient(tmp_path):
    cfg = compose(
        [
            "method=ppo_finsler",
            "task=SlopedHopper-12",
            f"run_dir={tmp_path}",
            "max_iterations=2",
            "compile=false",
            "collector.sync=true",
            *TINY,
        ]
    )
    res = train(cfg)
    coef = [row["train/shaping_coef"] for row in res.history]
    assert all(c > 0 for c in coef)
    # the fixed rule logs none
    cfg = compose(
        [
            "method=ppo_finsler",
            "task=SlopedHopper-12",
            "task.cost_rule=fixed",
            f"run_dir={tmp_path / 'fixed'}",
            "max_iterations=1",
            "compile=false",
            "collector.sync=true",
            *TINY,
        ]
    )
    assert "train/shaping_coef" not in train(cfg).history[-1]


def test_the_running_state_is_shared_and_checkpointed(tmp_path):
    """``graph.make_shaping_stats``: the workers' shaping transform updates the learner's
    shared tensors, and the checkpoint carries them (so a resumed run goes on exactly:
    tests/test_overlap.py's exact-resume test trains a MuJoCo task under the rule)."""
    from firl_torchrl.recipes import checkpoint

    cfg = compose(["method=ppo_finsler", "task=SlopedHopper-12", *TINY])
    stats = graph.make_shaping_stats(cfg)
    assert stats.is_shared() and float(stats["cost_scale"]) == 0.0
    env = graph.make_env_factory(cfg, 0, shaping_stats=stats)()
    td = env.rollout(5)
    assert float(stats["cost_scale"]) > 0
    last = td["next", "shaping_coef"][:, -1]  # [envs, 1]: the coefficient of the last step
    torch.testing.assert_close(last, stats["shaping_coef"].expand_as(last))
    env.close()
    assert graph.make_shaping_stats(compose(["method=ppo", "task=SlopedHopper-12"])) is None
    fixed = compose(["method=ppo_finsler", "task=SlopedHopper-12", "task.cost_rule=fixed"])
    assert graph.make_shaping_stats(fixed) is None
    run = tmp_path / "run"
    train(
        compose(
            [
                "method=ppo_finsler",
                "task=SlopedHopper-12",
                f"run_dir={run}",
                "max_iterations=1",
                "compile=false",
                "collector.sync=true",
                *TINY,
            ]
        )
    )
    saved = checkpoint.load_checkpoint(run)["shaping"]
    assert set(saved) == {"reward_scale", "cost_scale", "shaping_coef"}
    assert float(saved["shaping_coef"]) > 0


def test_scale_state_is_checked():
    with pytest.raises(ValueError, match="scale_state"):
        _auto(scale_state=TensorDict({"reward_scale": torch.zeros(())}, []))
    with pytest.raises(ValueError, match="scale_state"):
        FinslerTransform(velocity_key="vel", scale_state=TensorDict({}, []))
