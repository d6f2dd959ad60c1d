"""The nested-CVaR methods' Polyak target critic (``method.loss.delay_value``,
``method.target_polyak``; :func:`firl_torchrl.recipes.graph.make_target_updater`).

Without a target critic the deep nested-CVaR critic diverged on the seeds' terrain: the
Rockafellar-Uryasev target ``q + min(y - q, 0) / alpha`` has slope ``1 / alpha = 10`` in the
bootstrap ``V_alpha(x')`` wherever the VaR atom ``q`` lags ``y``, and ``V_alpha`` fell by
about 2 per iteration without bound (docs/risk_measurements.md). These tests pin the wiring."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from conftest import TINY
from firl_torchrl.objectives import ForeachSoftUpdate
from firl_torchrl.recipes.config import RecipeError, compose
from firl_torchrl.recipes.graph import make_target_updater
from firl_torchrl.recipes.train import build_modules, train


@pytest.mark.parametrize("method", ["firl", "dist_ppo"])
def test_nested_methods_keep_a_polyak_target_critic(method):
    cfg = compose([f"method={method}", "task=DirectionalTerrain-contour"])
    assert cfg.method.loss.delay_value is True and cfg.method.target_polyak == 0.98
    _, _, loss, _ = build_modules(cfg, 0)
    updater = make_target_updater(cfg, loss)
    # firl: its plain V-only target and one foreach lerp; dist_ppo: TorchRL's SoftUpdate
    assert isinstance(updater, ForeachSoftUpdate if method == "firl" else SoftUpdate)


@pytest.mark.parametrize("method", ["ppo", "ppo_finsler", "cvar_ppo"])
def test_gae_methods_have_no_target_critic(method):
    cfg = compose([f"method={method}", "task=DirectionalTerrain-contour"])
    _, _, loss, _ = build_modules(cfg, 0)
    assert make_target_updater(cfg, loss) is None


def test_the_target_trails_the_online_critic_by_polyak_averaging(tmp_path):
    """After training, the target critic differs from both its initial copy and the online
    critic; one more update moves it by exactly ``(1 - eps) (online - target)``."""
    cfg = compose(["method=firl", f"run_dir={tmp_path}", "max_iterations=2", *TINY])
    res = train(cfg)
    _, _, loss0, _ = build_modules(cfg, int(cfg.seed))
    init = TensorDict.from_module(loss0.target_critic_network).clone()
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    _, _, loss, _ = build_modules(cfg, int(cfg.seed))
    updater = make_target_updater(cfg, loss)
    loss.load_state_dict(ckpt["loss"])
    target = TensorDict.from_module(loss.target_critic_network).clone()
    assert set(target.keys()) == {"value_net"}  # V' only: the head has no target
    online = TensorDict.from_module(loss.critic_network).select("value_net").detach().clone()
    moved = (target - init).abs().apply(lambda t: t.max().reshape(1))
    apart = (target - online).abs().apply(lambda t: t.max().reshape(1))
    assert any(float(v) > 0 for v in moved.values(True, True))
    assert any(float(v) > 0 for v in apart.values(True, True))
    updater.step()
    expected = target + (online - target) * (1.0 - 0.98)
    after = TensorDict.from_module(loss.target_critic_network)
    for key, value in expected.items(True, True):
        torch.testing.assert_close(after.get(key), value, rtol=1e-5, atol=1e-6)
    assert res.iterations == 2


def test_the_foreach_update_is_softupdate_bit_for_bit():
    """firl's updater moves the target exactly as TorchRL's SoftUpdate moves one
    (``target.lerp_(online, 1 - eps)`` on the TensorDict), and the loss runs functional=False."""
    cfg = compose(["method=firl", "task=DirectionalTerrain-contour"])
    assert cfg.method.loss.functional is False
    _, _, loss, _ = build_modules(cfg, 0)
    updater = make_target_updater(cfg, loss)
    assert isinstance(updater, ForeachSoftUpdate) and updater.eps == 0.98
    with torch.no_grad():
        for p in loss.critic_network.value_net.parameters():
            p.add_(torch.randn_like(p))
    online = TensorDict.from_module(loss.critic_network).select("value_net")
    expected = TensorDict.from_module(loss.target_critic_network).detach().clone()
    for _ in range(3):
        updater.step()
        expected.lerp_(online.detach(), 1 - 0.98)  # SoftUpdate._step
    after = TensorDict.from_module(loss.target_critic_network)
    for key, value in expected.items(True, True):
        assert torch.equal(after.get(key), value), key


@pytest.mark.parametrize("value", [0.0, 1.0, 1.5, -0.1])
def test_bad_polyak_factor_names_the_parameter(value):
    cfg = compose(
        ["method=firl", "task=DirectionalTerrain-contour", f"method.target_polyak={value}"]
    )
    _, _, loss, _ = build_modules(cfg, 0)
    with pytest.raises(RecipeError, match=r"method\.target_polyak must lie in \(0, 1\)"):
        make_target_updater(cfg, loss)
