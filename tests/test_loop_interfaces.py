"""The loop knows no method: per-batch hooks, the critic registry, the loss's networks."""

from __future__ import annotations

import inspect

import pytest
import torch
from omegaconf import OmegaConf

from conftest import TINY
from firl_torchrl.objectives.hooks import BatchHook, batch_hooks, run_batch_hooks
from firl_torchrl.recipes import RecipeError, compose, graph, train
from firl_torchrl.recipes import train as train_module


def test_the_loop_names_no_method():
    src = inspect.getsource(train_module)
    for word in ("cppo", "update_constraint", "cvar_penalty", "CVaRPPO"):
        assert word not in src, word


class _Recorder:
    """A hook that records its calls and reports the epoch."""

    def __init__(self):
        self.calls = []

    def on_batch(self, data, epoch):
        self.calls.append((epoch, tuple(data.batch_size), "advantage" in data.keys()))
        return {"rec_epoch": torch.tensor(float(epoch))} if epoch == 0 else {}


def test_a_loss_hook_runs_every_epoch_after_the_estimator_and_is_logged(tmp_path, monkeypatch):
    make_loss = graph.make_loss
    recorder = _Recorder()

    def with_hook(cfg, actor, critic):
        loss = make_loss(cfg, actor, critic)
        loss.batch_hooks = lambda: (recorder,)
        return loss

    monkeypatch.setattr(graph, "make_loss", with_hook)
    cfg = compose(["method=ppo", f"run_dir={tmp_path}", "max_iterations=2", *TINY])
    cfg.ppo.epochs = 3
    res = train(cfg)
    # 2 iterations x 3 epochs, on the whole [num_envs, T] batch, with the advantage in it
    assert [c[0] for c in recorder.calls] == [0, 1, 2, 0, 1, 2]
    assert all(c[1] == (8, 8) and c[2] for c in recorder.calls)
    assert all(row["train/rec_epoch"] == 0.0 for row in res.history)


def test_batch_hooks_rejects_an_entry_without_on_batch():
    class Bad(torch.nn.Module):
        def batch_hooks(self):
            return (object(),)

    with pytest.raises(TypeError, match=r"Bad.batch_hooks\(\) returned .*on_batch"):
        batch_hooks(Bad())
    assert batch_hooks(torch.nn.Linear(1, 1)) == ()
    assert isinstance(_Recorder(), BatchHook)


def test_cppo_declares_its_dual_update_as_a_batch_hook(tmp_path):
    res = train(compose(["method=cvar_ppo", f"run_dir={tmp_path}", "max_iterations=1", *TINY]))
    (hook,) = batch_hooks(res.loss)
    assert "CVaRConstraintHook" in repr(hook)
    cppo = {k for k in res.history[-1] if k.startswith("train/cppo_")}
    assert cppo == {
        f"train/cppo_{k}"
        for k in ("num_trajectories", "penalty_mean", "cvar", "constraint", "lagrange", "eta")
    }
    assert run_batch_hooks((), None, 0) == {}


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
