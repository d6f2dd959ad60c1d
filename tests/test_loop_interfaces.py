"""The method's config builds its parts: the critic registry, the loss's networks."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from conftest import TINY
from firl_torchrl.recipes import RecipeError, compose, graph, train


def test_critic_registry_selects_by_method_critic_and_names_the_valid_ones(tmp_path):
    assert {"scalar", "quantile", "nested", "nested_q"} <= set(graph.CRITICS)
    assert graph.CRITICS["nested"].reads == ("num_quantiles",)
    cfg = compose(["method=ppo", "method.critic=nope", *TINY, f"run_dir={tmp_path / 'r'}"])
    with pytest.raises(RecipeError, match=r"method.critic must be one of .*'scalar'.*'nope'"):
        train(cfg)
    assert not (tmp_path / "r").exists()

    built = []

    @graph.register_critic("test_scalar_again")
    def again(env, cfg):
        built.append(cfg.method.name)
        return graph.scalar_critic(env, cfg)

    try:
        with pytest.raises(ValueError, match="registered already"):
            graph.register_critic("test_scalar_again")(again)
        res = train(
            compose(
                [
                    "method=ppo",
                    "method.critic=test_scalar_again",
                    f"run_dir={tmp_path / 'new'}",
                    "max_iterations=1",
                    *TINY,
                ]
            )
        )
        assert built == ["ppo"] and res.iterations == 1
    finally:
        del graph.CRITICS["test_scalar_again"]


def test_make_loss_passes_the_networks_the_target_takes():
    from firl_torchrl.modules import make_nested_cvar_critic
    from firl_torchrl.objectives import QuantileCriticLoss

    critic = make_nested_cvar_critic(4, in_features=3)
    cfg = OmegaConf.create(
        {"method": {"loss": {"_target_": "firl_torchrl.objectives.QuantileCriticLoss"}}}
    )
    loss = graph.make_loss(cfg, torch.nn.Linear(1, 1), critic)  # the actor is not taken
    assert isinstance(loss, QuantileCriticLoss)
