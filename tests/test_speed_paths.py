"""The speed paths give the plain path's results at a fixed seed.

* ``method.loss.functional=false`` (TorchRL's ``ClipPPOLoss`` calls the actor and critic
  directly instead of swapping a parameter TensorDict into them at every call): the same
  computation, so bit-equal. The scalar-critic PPO recipes (ppo, ppo_finsler) and firl (its
  target critic a plain module beside the loss) use it.
* ``compile=true`` compiles firl's estimator's network part as well
  (:func:`~firl_torchrl.recipes.speed.compile_estimator`): equal within float32 rounding.
* ``optim.fused=true`` (torch's fused CPU Adam kernel): the same update rule in another
  order of float32 operations, so equal within a stated tolerance, not bit for bit.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from conftest import TINY
from firl_torchrl.recipes import RecipeError, compose, train

RUN = [*TINY, "max_iterations=2", "checkpoint.every=2"]


def _train(tmp_path, name: str, *overrides: str):
    cfg = compose([f"run_dir={tmp_path}/{name}", *RUN, *overrides])
    return train(cfg)


def _params(res) -> dict[str, torch.Tensor]:
    return {
        **res.actor.state_dict(),
        **{f"critic.{k}": v for k, v in res.critic.state_dict().items()},
    }


@pytest.mark.parametrize("method", ["ppo", "ppo_finsler", "firl"])
def test_the_scalar_ppo_recipes_run_torchrls_loss_non_functionally(method):
    cfg = compose([f"method={method}", *RUN])
    assert cfg.method.loss.functional is False


@pytest.mark.parametrize("method", ["ppo", "ppo_finsler", "firl"])
def test_a_non_functional_ppo_loss_trains_bit_for_bit_like_the_functional_one(tmp_path, method):
    a = _train(tmp_path, "functional", f"method={method}", "method.loss.functional=true")
    b = _train(tmp_path, "direct", f"method={method}", "method.loss.functional=false")
    pa, pb = _params(a), _params(b)
    assert pa.keys() == pb.keys()
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
    strip = ("fps", "fps_collect")
    rows = [[{k: v for k, v in r.items() if k not in strip} for r in x.history] for x in (a, b)]
    assert rows[0] == rows[1]


def _close_runs(tmp_path, method: str, *speed_path: str, plain: tuple[str, ...] = ()):
    """Train ``method`` plainly (with the overrides ``plain``) and with ``speed_path``; assert
    the two runs agree within float32 rounding: weights (two iterations, dozens of Adam steps
    on data collected by the updated policy, move by ~1e-2 from their start) and the logged
    objective."""
    extra = ["method.num_quantiles=8"] if method == "firl" else []
    a = _train(tmp_path, "plain", f"method={method}", *extra, *plain)
    b = _train(tmp_path, "fast", f"method={method}", *speed_path, *extra)
    pa, pb = _params(a), _params(b)
    for k in pa:
        torch.testing.assert_close(pb[k], pa[k], rtol=1e-4, atol=1e-5, msg=k)
    for ra, rb in zip(a.history, b.history, strict=True):
        assert ra.keys() == rb.keys()
        la, lb = ra["train/loss_objective"], rb["train/loss_objective"]
        assert abs(la - lb) <= 1e-3 * abs(la) + 1e-6, (la, lb)


@pytest.mark.parametrize("method", ["ppo", "firl"])
def test_fused_adam_trains_like_the_default_adam_within_float32_rounding(tmp_path, method):
    _close_runs(tmp_path, method, "optim.fused=true")


def test_fused_adam_needs_a_boolean(tmp_path):
    with pytest.raises(RecipeError, match="optim.fused"):
        _train(tmp_path, "bad", "method=ppo", "optim.fused=maybe")


@pytest.mark.parametrize("method", ["ppo", "firl", "firl:method.loss.head_epochs=1"])
def test_a_compiled_loss_trains_like_the_eager_one_within_float32_rounding(tmp_path, method):
    # compiles the loss's forward and backward once (about 20-30 s on 2 CPU cores); with
    # head_epochs the loss has two graphs, with and without the head, switched per epoch
    method, *overrides = method.split(":")
    epochs = ["ppo.epochs=2"] if overrides else []
    _close_runs(tmp_path, method, "compile=true", *overrides, *epochs, plain=(*overrides, *epochs))


def test_compile_names_the_missing_compiler(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # no c++, g++ or clang++ here
    monkeypatch.delenv("CXX", raising=False)
    with pytest.raises(RecipeError, match="compile=true.*C\\+\\+ compiler"):
        _train(tmp_path, "nocxx", "method=ppo", "compile=true")
    assert not (tmp_path / "nocxx").exists()  # rejected before the run folder is made


def test_compile_auto_without_a_compiler_says_so_in_one_line_and_stays_eager(
    tmp_path, monkeypatch, capsys
):
    from firl_torchrl.recipes.speed import AUTO_MIN_ITERATIONS, resolve_speed

    monkeypatch.setenv("PATH", str(tmp_path))  # no c++, g++ or clang++ here
    monkeypatch.delenv("CXX", raising=False)
    long = f"max_iterations={AUTO_MIN_ITERATIONS}"
    cfg = resolve_speed(compose(["task=SlopedHopper-12", long, "collector.sync=auto"]))
    assert cfg.compile is False  # eager: the rest of the fast path stays
    assert cfg.optim.fused is True and cfg.collector.sync is False
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("compile=auto") and "C++ compiler" in lines[0]


def test_compile_where_dynamo_is_unsupported_is_a_clear_error(tmp_path, monkeypatch):
    import torch._dynamo

    monkeypatch.setattr(torch._dynamo, "is_dynamo_supported", lambda: False)
    with pytest.raises(RecipeError, match="compile=true: torch.compile is not supported"):
        _train(tmp_path, "nodynamo", "method=ppo", "compile=true")


def test_the_actor_keeps_one_row_of_bounds_for_a_batched_env():
    from firl_torchrl.envs import make_env
    from firl_torchrl.modules import make_tanh_normal_actor

    env = make_env("DirectionalTerrain", num_envs=8, seed=0)
    actor = make_tanh_normal_actor(
        env.action_spec, in_features=env.observation_spec["observation"].shape[-1]
    )
    lows = [
        m.distribution_kwargs["low"]
        for m in actor.modules()
        if getattr(m, "distribution_kwargs", None)
    ]
    assert lows and all(low.shape == env.action_spec.shape[-1:] for low in lows)


def test_epoch_minibatches_are_torchrls_replay_buffer_batches_rng_included():
    """The loop's minibatcher = ``rb.empty(); rb.extend(data); rb.sample()`` x n/mb with
    ``SamplerWithoutReplacement``: the same rows and the same global RNG stream, with the
    loss's own draws (the Monte-Carlo entropy) between the samples."""
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers import SamplerWithoutReplacement

    from firl_torchrl.recipes.train import epoch_minibatches

    data = TensorDict({"x": torch.randn(8, 32, 3), "i": torch.arange(256).view(8, 32)}, [8, 32])
    rb = ReplayBuffer(
        storage=LazyTensorStorage(256), sampler=SamplerWithoutReplacement(), batch_size=32
    )

    def torchrl_epoch():
        rb.empty()
        rb.extend(data.reshape(-1))
        for _ in range(8):
            yield rb.sample()

    def run(epoch) -> list:
        torch.manual_seed(0)
        out = []
        for _ in range(3):
            for batch in epoch():
                out += [batch["i"].clone(), batch["x"].clone(), torch.rand(2)]
        return [*out, torch.rand(3)]

    ours = run(lambda: epoch_minibatches(data, 32))
    theirs = run(torchrl_epoch)
    assert len(ours) == len(theirs) and all(torch.equal(a, b) for a, b in zip(ours, theirs))


def test_the_compiled_premium_estimator_equals_the_eager_one_within_float32_rounding():
    """compile=true: firl's estimator runs its network part (V on [x; x'], the head, the
    target's V', kappa, y) compiled and TorchRL's GAE kernel eager; the other estimators are
    left as they are."""
    from firl_torchrl.recipes.speed import compile_estimator
    from firl_torchrl.recipes.train import build_modules

    cfg = compose(["method=firl", *RUN])
    _, _, loss, est = build_modules(cfg, 0)
    cfg_ppo = compose(["method=ppo", *RUN])
    _, _, _, gae = build_modules(cfg_ppo, 0)
    assert compile_estimator(gae) is gae and not hasattr(gae, "compile_terms")
    g = torch.Generator().manual_seed(0)
    B, T = 4, 16
    obs = est.value_network.obs_keys[0]
    D = loss.critic_network.value_net[0].in_features
    A = loss.critic_network.action_dim
    done = torch.rand(B, T, 1, generator=g) < 0.1
    td = TensorDict(
        {
            obs: torch.randn(B, T, D, generator=g),
            "action": torch.rand(B, T, A, generator=g) * 2 - 1,
            "next": {
                obs: torch.randn(B, T, D, generator=g),
                "reward": torch.randn(B, T, 1, generator=g),
                "done": done,
                "terminated": done.clone(),
                "task": {"fall": done.clone()},
            },
        },
        [B, T],
    )
    kw = loss.target_estimator_kwargs()
    with torch.no_grad():
        eager = est(td.clone(), **kw)
        assert compile_estimator(est) is est and est._compiled_terms is not None
        fast = est(td.clone(), **kw)
    for key in ("advantage", "value_target", "state_value", ("premium", "kappa")):
        torch.testing.assert_close(fast[key], eager[key], rtol=1e-5, atol=1e-6, msg=str(key))
    torch.testing.assert_close(fast["premium", "target"], eager["premium", "target"])
