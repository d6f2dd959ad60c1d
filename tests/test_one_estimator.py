"""One value estimator per run (issue 45 item 2): the recipe's estimator is the loss's own,
built by ``loss.make_value_estimator`` with ``method.value``'s hyperparameters, so ``set_keys``
and the ``alpha`` setter reach the estimator the loop calls, and ``alpha`` is set once."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf, open_dict

from conftest import TINY
from firl_torchrl.recipes import checkpoint
from firl_torchrl.recipes.config import RecipeError, compose
from firl_torchrl.recipes.graph import make_optimizer, make_value_estimator
from firl_torchrl.recipes.train import build_modules, train

METHODS = ("ppo", "cvar_ppo", "dist_ppo", "firl", "firl_nested")


@pytest.mark.parametrize("method", METHODS)
def test_the_recipe_estimator_is_the_loss_own(method):
    cfg = compose([f"method={method}", "task=DirectionalTerrain", *TINY])
    _, critic, loss, advantage = build_modules(cfg, 0)
    assert advantage is loss.value_estimator and advantage.value_network is critic
    assert float(advantage.gamma) == pytest.approx(cfg.method.value.gamma)
    if "lmbda" in cfg.method.value:
        assert float(advantage.lmbda) == pytest.approx(cfg.method.value.lmbda)
    loss.set_keys(advantage="adv2")
    assert advantage.tensor_keys.advantage == "adv2"
    if hasattr(advantage, "alpha"):  # the risk estimators: alpha is the loss's, set once
        assert advantage.alpha == loss.alpha == cfg.method.loss.alpha
        loss.alpha = 0.25
        assert advantage.alpha == 0.25


def test_firl_estimator_keeps_the_value_hyperparameters():
    cfg = compose(["method=firl", "task=DirectionalTerrain", *TINY])
    with open_dict(cfg):
        cfg.method.value.premium_after_event = True
        cfg.method.value.premium_params = "target"
        cfg.method.loss.target_head = True
    _, _, loss, advantage = build_modules(cfg, 0)
    assert (advantage.premium_after_event, advantage.premium_params) == (True, "target")
    assert "event_seen" in dict(advantage.named_buffers())


def test_a_value_alpha_that_differs_from_the_loss_is_refused():
    cfg = compose(["method=firl", "task=DirectionalTerrain", *TINY])
    _, _, loss, _ = build_modules(cfg, 0)
    old = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    old.method.value.alpha = 0.1  # what a run saved before 2026-12-25 holds: the loss's copy
    assert make_value_estimator(old, loss).alpha == 0.1
    old.method.value.alpha = 0.3
    with pytest.raises(RecipeError, match=r"method.value.alpha=0.3 .* method.loss.alpha=0.1"):
        make_value_estimator(old, loss)


def test_the_checkpoint_holds_the_estimator_in_the_loss_and_resume_restores_it(tmp_path):
    """The checkpoint's ``"loss"`` holds the loss's own estimator (``_value_estimator.*``: the
    premium gate, gamma, lambda); a checkpoint that kept it apart (``"estimator"``, until this
    change) or not at all (before 2026-12-25) resumes too."""
    over = ["method=firl", "task=DirectionalTerrain", *TINY, f"run_dir={tmp_path}"]
    train(compose([*over, "max_iterations=1", "task.firl.premium_after_event=true"]))
    ckpt = checkpoint.load_checkpoint(tmp_path)
    prefix = checkpoint.ESTIMATOR_PREFIX
    own = {k[len(prefix) :] for k in ckpt["loss"] if k.startswith(prefix)}
    assert own == {"gamma", "lmbda", "event_seen"} and "estimator" not in ckpt
    cfg = compose([*over, "task.firl.premium_after_event=true"])
    window = {k: [] for k in ckpt["window"]}

    def resumed(state):
        _, _, loss, advantage = build_modules(cfg, 0)
        checkpoint.load_resume_state(state, loss, make_optimizer(cfg, loss), window)
        return bool(advantage.event_seen)

    ckpt["loss"][prefix + "event_seen"] = torch.tensor(True)
    assert resumed(ckpt)
    # the estimator apart, as ``"estimator"``
    old = {**ckpt, "loss": {k: v for k, v in ckpt["loss"].items() if not k.startswith(prefix)}}
    old["estimator"] = {k: ckpt["loss"][prefix + k] for k in own}
    assert resumed(old)
    # before 2026-12-25: no estimator state; it stays as built
    del old["estimator"]
    assert not resumed(old)
