"""FiRL's MuJoCo recipe of its own (issue 42 item 3; docs/notes/2026-12-25_firl-mujoco-recipe.md):
the task's entropy bonus, the target's half-life in iterations, clipping per group and no
premium before the head has seen an event, with the DirectionalTerrain recipe (the demo) as it
was."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from firl_torchrl.modules import make_risk_premium_critic
from firl_torchrl.objectives import RiskPremiumGAE
from firl_torchrl.recipes import RecipeError, compose, graph
from firl_torchrl.recipes.demo import PRESET
from firl_torchrl.recipes.train import build_modules


def _modules(*overrides):
    cfg = compose(list(overrides))
    return cfg, build_modules(cfg, 0)[2]


def test_the_demo_recipe_is_unchanged():
    cfg, loss = _modules("method=firl", "task=DirectionalTerrain", *PRESET)
    assert cfg.method.loss.entropy_coeff == 0.03
    assert cfg.method.value.premium_after_event is False
    # 4 epochs x 4096 / 512 = 32 steps per iteration: 0.98 per step, bit for bit
    assert graph.make_target_updater(cfg, loss).eps == 0.98
    (group,) = graph.clip_groups(cfg, loss)
    assert len(group) == len([p for p in loss.parameters() if p.requires_grad])


def test_the_mujoco_recipe():
    """The pilots' decision: entropy 0 (and obs_norm); clipping per group, the premium gate
    and the target's half-life in iterations stay options, off."""
    cfg, loss = _modules("method=firl", "task=SlopedHopper-12-wind")
    assert cfg.method.loss.entropy_coeff == 0.0 and cfg.task.obs_norm is True
    assert cfg.method.value.premium_after_event is False
    assert cfg.method.clip_per_group is False and cfg.method.target_polyak_steps is None
    assert graph.make_target_updater(cfg, loss).eps == 0.98
    assert len(graph.clip_groups(cfg, loss)) == 1


def test_clipping_per_group_splits_the_actor_from_the_critic():
    cfg, loss = _modules(
        "method=firl", "task=SlopedHopper-12-wind", "task.firl.clip_per_group=true"
    )
    actor, rest = graph.clip_groups(cfg, loss)
    assert {id(p) for p in actor} == {id(p) for p in loss.actor_network.parameters()}
    assert not {id(p) for p in actor} & {id(p) for p in rest}


@pytest.mark.parametrize("epochs,batch,mbs", [(10, 2048, 64), (4, 4096, 512), (2, 2048, 1024)])
def test_target_half_life_does_not_depend_on_the_minibatch_count(epochs, batch, mbs):
    """The target moves as far per iteration at any count: eps ** steps = 0.98 ** 32."""
    cfg, loss = _modules(
        "method=firl",
        "task=SlopedHopper-12",
        "method.target_polyak_steps=32",
        f"ppo.epochs={epochs}",
        f"collector.frames_per_batch={batch}",
        f"ppo.mini_batch_size={mbs}",
    )
    eps = graph.make_target_updater(cfg, loss).eps
    steps = epochs * batch // mbs
    assert eps**steps == pytest.approx(0.98**32, rel=1e-9)


def test_target_polyak_steps_null_is_per_step_and_bad_values_are_named():
    cfg, loss = _modules("method=firl", "task=SlopedHopper-12")  # the default: per step
    assert graph.make_target_updater(cfg, loss).eps == 0.98
    cfg, loss = _modules("method=firl", "task=SlopedHopper-12", "method.target_polyak_steps=0")
    with pytest.raises(RecipeError, match="method.target_polyak_steps=0"):
        graph.make_target_updater(cfg, loss)


def test_clip_per_group_needs_a_plain_actor():
    cfg, loss = _modules("method=firl_nested", "task=SlopedHopper-12", "method.clip_per_group=true")
    if getattr(loss, "functional", False):
        with pytest.raises(RecipeError, match="clip_per_group"):
            graph.clip_groups(cfg, loss)


def _batch(fall: bool, B=4, T=6):
    torch.manual_seed(0)
    falls = torch.zeros(B, T, 1, dtype=torch.bool)
    falls[0, 2] = fall
    return TensorDict(
        {
            "observation": torch.randn(B, T, 3),
            "action": torch.randint(2, (B, T)),
            "next": {
                "observation": torch.randn(B, T, 3),
                "reward": torch.randn(B, T, 1),
                "done": falls.clone(),
                "terminated": falls.clone(),
                "task": {"fall": falls},
            },
        },
        [B, T],
    )


def test_no_premium_before_the_head_has_seen_an_event():
    critic = make_risk_premium_critic(in_features=3, num_actions=2)
    gated = RiskPremiumGAE(
        gamma=0.99, lmbda=0.95, value_network=critic, alpha=0.1, premium_after_event=True
    )
    free = RiskPremiumGAE(gamma=0.99, lmbda=0.95, value_network=critic, alpha=0.1)
    kappa = ("premium", "kappa")
    # batches without an event: no premium, however many
    for _ in range(2):
        assert bool((gated(_batch(False))[kappa] == 0).all())
    assert not bool(gated.event_seen)
    # the first batch with an event: still none in that call (the head has not trained on it)
    assert bool((gated(_batch(True))[kappa] == 0).all())
    assert bool(gated.event_seen)
    # from the next call on: the premium the ungated estimator gives
    torch.testing.assert_close(gated(_batch(False))[kappa], free(_batch(False))[kappa])
    assert bool((free(_batch(False))[kappa] < 0).any())
    # the gate travels in state_dict (a resumed run keeps it open)
    again = RiskPremiumGAE(
        gamma=0.99, lmbda=0.95, value_network=critic, alpha=0.1, premium_after_event=True
    )
    again.load_state_dict(gated.state_dict())
    assert bool(again.event_seen)
