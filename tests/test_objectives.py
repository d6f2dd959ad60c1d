"""firl_torchrl.objectives: CVaRGAE, QuantileCriticLoss, FiRLNestedLoss, CVaRPPOLoss.

TorchRL's loss bar (shared/DESIGN.md) for each loss, the estimator's maths against TorchRL's
own GAE, truncation vs termination, the CPPO penalty bookkeeping, and a small stochastic
chain on which FiRLNestedLoss learns the risk-averse policy at alpha=0.1 and the risk-neutral one
at alpha=1.
"""

from __future__ import annotations

import contextlib

import pytest
import torch
from tensordict import TensorDict
from torchrl.modules import MLP, ValueOperator
from torchrl.objectives import HardUpdate, SoftUpdate, ValueEstimators
from torchrl.objectives.value import GAE, TD0Estimator
from torchrl.objectives.value.functional import generalized_advantage_estimate

from firl_torchrl.modules import (
    STATE_VALUE_QUANTILES,
    VALUE_TARGET_QUANTILES,
    make_categorical_actor,
    make_nested_cvar_critic,
    make_quantile_critic,
)
from firl_torchrl.objectives import (
    CVaRGAE,
    CVaRPPOLoss,
    FiRLNestedLoss,
    QuantileCriticLoss,
    RiskValueEstimators,
    trajectory_returns,
)
from firl_torchrl.risk import cvar

OBS, K = 3, 8


@contextlib.contextmanager
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def _batch(B=4, T=6, seed=0, actor=None):
    """A [B, T] batch: termination at t=2 in every row, a truncation at (0, 4)."""
    g = torch.Generator().manual_seed(seed)
    done = torch.zeros(B, T, 1, dtype=torch.bool)
    done[:, 2] = True
    terminated = done.clone()
    done[0, 4] = True  # truncated: done, not terminated
    td = TensorDict(
        {
            "observation": torch.randn(B, T, OBS, generator=g),
            "next": {
                "observation": torch.randn(B, T, OBS, generator=g),
                "reward": torch.randn(B, T, 1, generator=g),
                "done": done,
                "terminated": terminated,
            },
        },
        [B, T],
    )
    if actor is not None:
        with torch.no_grad():
            actor(td)
        td.exclude("logits", inplace=True)
    return td


def _actor(seed=0):
    torch.manual_seed(seed)
    return make_categorical_actor(2, in_features=OBS, num_cells=(8,))


def _qcritic(seed=1):
    torch.manual_seed(seed)
    return make_quantile_critic(K, in_features=OBS, num_cells=(16,), last_layer_gain=1.0)


def _vcritic(seed=2):
    torch.manual_seed(seed)
    return ValueOperator(MLP(in_features=OBS, out_features=1, num_cells=[16]), ["observation"])


def _ncritic(seed=1):
    torch.manual_seed(seed)
    return make_nested_cvar_critic(K, in_features=OBS, num_cells=(16,), last_layer_gain=1.0)


def _make(name, seed=0, **kw):
    if name == "quantile_critic":
        loss = QuantileCriticLoss(_qcritic(seed + 1), alpha=0.25, critic_target="return", **kw)
        loss.make_value_estimator(gamma=0.9, lmbda=0.5)
    elif name == "firl":
        loss = FiRLNestedLoss(
            _actor(seed), _qcritic(seed + 1), alpha=0.25, critic_target="return", **kw
        )
        loss.make_value_estimator(gamma=0.9, lmbda=0.5)
    elif name == "quantile_critic_nested":
        loss = QuantileCriticLoss(_ncritic(seed + 1), alpha=0.25, **kw)
        loss.make_value_estimator(gamma=0.9)
    elif name == "firl_nested":
        loss = FiRLNestedLoss(_actor(seed), _ncritic(seed + 1), alpha=0.25, **kw)
        loss.make_value_estimator(gamma=0.9)
    else:
        loss = CVaRPPOLoss(
            _actor(seed), _vcritic(seed + 2), threshold=-1.0, alpha=0.25, lagrange_init=0.5, **kw
        )
        loss.make_value_estimator(ValueEstimators.GAE, gamma=0.9, lmbda=0.5)
    return loss


LOSSES = ["quantile_critic", "firl", "cppo", "quantile_critic_nested", "firl_nested"]


def _data_for(loss, seed=0):
    actor = getattr(loss, "actor_network", None)
    if actor is None:
        return _batch(seed=seed)
    with torch.no_grad(), loss.actor_network_params.to_module(actor):
        return _batch(seed=seed, actor=actor)


def _loss_keys(td):
    return [k for k in td.keys() if k.startswith("loss_")]


# --------------------------------------------------------------------------- CVaRGAE


def _quantile_batch(B=3, T=5, seed=0, K=6):
    td = _batch(B, T, seed)
    g = torch.Generator().manual_seed(seed + 100)
    td[STATE_VALUE_QUANTILES] = torch.randn(B, T, K, generator=g)
    td["next", STATE_VALUE_QUANTILES] = torch.randn(B, T, K, generator=g)
    return td


def test_cvargae_alpha_one_matches_torchrl_gae_on_the_mean():
    td = _quantile_batch()
    ours = CVaRGAE(gamma=0.9, lmbda=0.7, value_network=None, alpha=1.0)(td.clone())
    ref_in = td.clone()
    ref_in["state_value"] = td[STATE_VALUE_QUANTILES].mean(-1, keepdim=True)
    ref_in["next", "state_value"] = td["next", STATE_VALUE_QUANTILES].mean(-1, keepdim=True)
    ref = GAE(gamma=0.9, lmbda=0.7, value_network=None)(ref_in)
    torch.testing.assert_close(ours["advantage"], ref["advantage"])
    torch.testing.assert_close(ours["value_target"], ref["value_target"])


@pytest.mark.parametrize("tail", ["lower", "upper"])
@pytest.mark.parametrize("lmbda", [0.0, 0.6, 1.0])
def test_cvargae_is_gae_on_cvar_values(tail, lmbda):
    td = _quantile_batch(seed=1)
    out = CVaRGAE(gamma=0.95, lmbda=lmbda, value_network=None, alpha=0.3, tail=tail)(td.clone())
    v = cvar(td[STATE_VALUE_QUANTILES], 0.3, tail=tail).unsqueeze(-1)
    nv = cvar(td["next", STATE_VALUE_QUANTILES], 0.3, tail=tail).unsqueeze(-1)
    adv, vt = generalized_advantage_estimate(
        0.95,
        lmbda,
        v,
        nv,
        td["next", "reward"],
        td["next", "done"],
        td["next", "terminated"],
        time_dim=1,
    )
    torch.testing.assert_close(out["advantage"], adv)
    torch.testing.assert_close(out["value_target"], vt)
    torch.testing.assert_close(out["state_value"], v)


def test_cvargae_truncation_bootstraps_termination_does_not():
    td = _quantile_batch(B=1, T=6)
    out = CVaRGAE(gamma=0.9, lmbda=0.5, value_network=None)(td.clone())
    r = td["next", "reward"][0, :, 0]
    nz = td["next", STATE_VALUE_QUANTILES][0]
    y = out[VALUE_TARGET_QUANTILES][0]
    # t=2 terminated: the target is the reward alone, every atom
    torch.testing.assert_close(y[2], r[2].expand(y.shape[-1]))
    # t=4 truncated (done, not terminated) and t=0 (not done): bootstrap on Z(x')
    for t in (0, 4):
        torch.testing.assert_close(y[t], r[t] + 0.9 * nz[t])
    # the advantage does not cross a done: rewards after t=2 leave A_0..A_2 unchanged
    td2 = td.clone()
    td2["next", "reward"][0, 3:] += 100.0
    out2 = CVaRGAE(gamma=0.9, lmbda=0.5, value_network=None)(td2)
    torch.testing.assert_close(out2["advantage"][0, :3], out["advantage"][0, :3])
    # ... nor across the truncation at t=4
    td3 = td.clone()
    td3["next", "reward"][0, 5] += 100.0
    out3 = CVaRGAE(gamma=0.9, lmbda=0.5, value_network=None)(td3)
    torch.testing.assert_close(out3["advantage"][0, :5], out["advantage"][0, :5])


def test_cvargae_lambda_interpolates_between_cvar_and_mean():
    """In expectation, one step of the CVaR advantage scores the next state's return
    distribution by (1 - lambda) CVaR_alpha + lambda mean (the documented property)."""
    atoms = torch.tensor([-8.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    n = atoms.numel()
    # n episodes s0 -> s1 -> end; at s1 the reward is one atom of Z(s1) (so Z(s1) is exact)
    z0 = torch.zeros(n, 2, n)
    z0[:, 1] = atoms
    nz = torch.zeros(n, 2, n)
    nz[:, 0] = atoms
    done = torch.zeros(n, 2, 1, dtype=torch.bool)
    done[:, 1] = True
    td = TensorDict(
        {
            STATE_VALUE_QUANTILES: z0,
            "next": {
                STATE_VALUE_QUANTILES: nz,
                "reward": torch.stack([torch.zeros(n), atoms], 1).unsqueeze(-1),
                "done": done,
                "terminated": done.clone(),
            },
        },
        [n, 2],
    )
    for lmbda in (0.0, 0.3, 0.95, 1.0):
        out = CVaRGAE(gamma=1.0, lmbda=lmbda, value_network=None, alpha=0.1)(td.clone())
        score = out["advantage"][:, 0].mean() + out["state_value"][:, 0].mean()
        expected = (1 - lmbda) * cvar(atoms, 0.1, tail="lower") + lmbda * atoms.mean()
        torch.testing.assert_close(score, expected)


def test_cvargae_lambda_shift_targets_and_target_params():
    critic = _qcritic()
    td = _batch(seed=3)
    est = CVaRGAE(gamma=0.9, lmbda=0.5, value_network=critic, alpha=0.5, target="lambda_shift")
    out = est(td.clone())
    z = critic(td.clone())[STATE_VALUE_QUANTILES].detach()
    shift = out["value_target"] - out["state_value"]
    torch.testing.assert_close(out[VALUE_TARGET_QUANTILES], z + shift)
    # with target_params, Z(x') comes from them (zero net => bootstrap of 0 atoms)
    params = TensorDict.from_module(critic)
    zero = params.detach().clone().zero_()
    est0 = CVaRGAE(gamma=0.9, lmbda=0.5, value_network=critic)
    out0 = est0(td.clone(), params=params, target_params=zero)
    expected = td["next", "reward"].expand(-1, -1, K)
    torch.testing.assert_close(out0[VALUE_TARGET_QUANTILES], expected)


def test_cvargae_multi_batch_dims_kwargs_and_keys():
    critic = _qcritic()
    est = CVaRGAE(gamma=0.9, lmbda=0.5, value_network=critic)
    td = _batch(B=6, T=5).reshape(2, 3, 5)
    out = est(td.clone())
    assert out["advantage"].shape == (2, 3, 5, 1)
    assert out[VALUE_TARGET_QUANTILES].shape == (2, 3, 5, K)
    flat = est(_batch(B=6, T=5))
    torch.testing.assert_close(out["advantage"].reshape(6, 5, 1), flat["advantage"])
    # kwargs call == TensorDict call
    td = _batch(seed=4)
    adv, vt, vtq = est(
        observation=td["observation"],
        next_observation=td["next", "observation"],
        next_reward=td["next", "reward"],
        next_done=td["next", "done"],
        next_terminated=td["next", "terminated"],
    )
    ref = est(td)
    torch.testing.assert_close(adv, ref["advantage"])
    torch.testing.assert_close(vtq, ref[VALUE_TARGET_QUANTILES])
    with pytest.raises(KeyError, match="accepted"):
        est.set_keys(not_a_key="x")
    with pytest.raises(KeyError, match="not written by the critic"):
        est.set_keys(value_quantiles="nope")


def test_cvargae_errors_name_missing_keys_and_bad_args():
    est = CVaRGAE(gamma=0.9, lmbda=0.5, value_network=None)
    with pytest.raises(KeyError, match=STATE_VALUE_QUANTILES):
        est(_batch())
    td = _quantile_batch()
    del td["next", "reward"]
    with pytest.raises(KeyError, match="reward"):
        est(td)
    with pytest.raises(ValueError, match="alpha"):
        CVaRGAE(gamma=0.9, lmbda=0.5, value_network=None, alpha=0.0)
    with pytest.raises(ValueError, match="tail"):
        CVaRGAE(gamma=0.9, lmbda=0.5, value_network=None, tail="up")
    with pytest.raises(ValueError, match="target"):
        CVaRGAE(gamma=0.9, lmbda=0.5, value_network=None, target="mc")
    with pytest.raises(ValueError, match="lmbda"):
        CVaRGAE(gamma=0.9, lmbda=1.5, value_network=None)


# --------------------------------------------------------------------------- loss bar


@pytest.mark.parametrize("name", LOSSES)
def test_outputs_named_and_diagnostics_not_loss(name):
    loss = _make(name)
    out = loss(_data_for(loss))
    expected = {
        "quantile_critic": {"loss_critic"},
        "firl": {"loss_objective", "loss_critic", "loss_entropy"},
        "cppo": {"loss_objective", "loss_critic", "loss_entropy"},
    }[name.removesuffix("_nested")]
    assert set(_loss_keys(out)) == expected
    diag = {
        "quantile_critic": {"cvar_value", "quantile_spread"},
        "firl": {"clip_fraction", "kl_approx", "entropy", "cvar_value", "quantile_spread"},
        "cppo": {"clip_fraction", "kl_approx", "entropy", "cvar_lagrange", "cvar_eta"},
    }[name.removesuffix("_nested")]
    assert diag <= set(out.keys())
    for k in out.keys():
        assert torch.isfinite(out[k]).all(), k
    assert set(loss.out_keys) <= set(out.keys())


@pytest.mark.parametrize("name", LOSSES)
def test_forward_leaves_no_state_and_diagnostics_only_in_output(name):
    # diagnostics leave the loss in its output TensorDict (TorchRL's way), never through a
    # mutable attribute: forward changes no attribute of the module, and FiRLNestedLoss does not
    # leak the names of ClipPPOLoss's critic slots it fills with its own diagnostics
    loss = _make(name)
    data = _data_for(loss)
    loss(data.clone())  # the first call fills TorchRL's lazy caches (in_keys, ...)
    before = {k: id(v) for k, v in vars(loss).items()}
    out = loss(data)
    assert {k: id(v) for k, v in vars(loss).items()} == before
    if name.startswith("firl"):
        assert not {"value_clip_fraction", "explained_variance"} & set(out.keys())
        # loss_critic hands its diagnostics back in ClipPPOLoss's (loss, ., .) slots
        est = loss.value_estimator
        _, cvar_value, spread = loss.loss_critic(est(data.clone()) if est else data)
        torch.testing.assert_close(cvar_value, out["cvar_value"])
        torch.testing.assert_close(spread, out["quantile_spread"])
    if "cvar_value" in out.keys():
        assert out["cvar_value"].requires_grad is False


@pytest.mark.parametrize("name", LOSSES)
def test_set_keys_unknown_raises_and_round_trip(name):
    loss = _make(name)
    with pytest.raises(ValueError, match="not an accepted"):
        loss.set_keys(not_a_key="x")
    data = _data_for(loss)
    ref = loss(data.clone())
    # rename inputs in the data and in the loss: same result
    loss.set_keys(reward="rew", done="dn", terminated="term")
    assert loss.tensor_keys.reward == "rew"
    assert loss.value_estimator.tensor_keys.reward == "rew"  # forwarded to the estimator
    renamed = data.clone()
    renamed["next", "rew"] = renamed["next"].pop("reward")
    renamed["next", "dn"] = renamed["next"].pop("done")
    renamed["next", "term"] = renamed["next"].pop("terminated")
    out = loss(renamed)
    for k in _loss_keys(ref):
        torch.testing.assert_close(out[k], ref[k])
    # and back
    loss.set_keys(reward="reward", done="done", terminated="terminated")
    out = loss(data.clone())
    for k in _loss_keys(ref):
        torch.testing.assert_close(out[k], ref[k])


@pytest.mark.parametrize("name", LOSSES)
def test_reduction(name):
    data = None
    outs = {}
    for red in ("none", "mean", "sum"):
        loss = _make(name, reduction=red)
        data = _data_for(loss) if data is None else data
        torch.manual_seed(0)
        outs[red] = loss(data.clone())
    for k in _loss_keys(outs["mean"]):
        none = outs["none"][k]
        assert none.shape == data.shape, (k, none.shape)
        torch.testing.assert_close(outs["mean"][k], none.mean())
        torch.testing.assert_close(outs["sum"][k], none.sum())
        assert outs["mean"][k].shape == ()
    with pytest.raises(ValueError, match="reduction"):
        _make(name, reduction="max")


@pytest.mark.parametrize("name", LOSSES)
def test_kwargs_call_equals_tensordict_call(name):
    loss = _make(name)
    data = _data_for(loss)
    kwargs = {}
    for key in loss.in_keys:
        key_t = (key,) if isinstance(key, str) else key
        kwargs["_".join(key_t)] = data.get(key)
    torch.manual_seed(0)
    ref = loss(data.clone())
    torch.manual_seed(0)
    got = loss(**kwargs)
    assert isinstance(got, tuple) and len(got) == len(loss.out_keys)
    for k, v in zip(loss.out_keys, got):
        torch.testing.assert_close(v, ref[k])


@pytest.mark.parametrize("name", LOSSES)
def test_state_dict_round_trip(name):
    a = _make(name, seed=0)
    b = _make(name, seed=10)
    data = _data_for(a)
    ref = a(data.clone())
    if name == "cppo":
        a.update_constraint(a.value_estimator(data.clone()))
        ref = a(data.clone())
    assert any(
        not torch.allclose(b(data.clone())[k], ref[k]) for k in _loss_keys(ref)
    )  # different weights, different losses
    b.load_state_dict(a.state_dict())
    out = b(data.clone())
    for k in _loss_keys(ref):
        torch.testing.assert_close(out[k], ref[k])
    if name == "cppo":
        assert float(b.lagrange) == float(a.lagrange) and float(b.eta) == float(a.eta)


def _grads(loss, data, key):
    loss.zero_grad(set_to_none=True)
    loss(data.clone())[key].backward()
    actor = {n: p.grad for n, p in loss.named_parameters() if n.startswith("actor_network_params")}
    critic = {
        n: p.grad for n, p in loss.named_parameters() if n.startswith("critic_network_params")
    }
    return actor, critic


def _touched(grads):
    return any(g is not None and g.abs().sum() > 0 for g in grads.values())


@pytest.mark.parametrize("name", ["firl", "cppo"])
def test_gradients_only_where_they_belong(name):
    loss = _make(name)
    data = _data_for(loss)
    for key in ("loss_objective", "loss_entropy"):
        actor, critic = _grads(loss, data, key)
        assert _touched(actor) and not _touched(critic), key
    actor, critic = _grads(loss, data, "loss_critic")
    assert _touched(critic) and not _touched(actor)


def test_quantile_critic_loss_gradients_and_targets_detached():
    loss = _make("quantile_critic")
    data = _batch()
    loss.value_estimator(data)  # targets now in the data, computed without grad
    assert not data[VALUE_TARGET_QUANTILES].requires_grad
    out = loss(data)
    out["loss_critic"].backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in loss.parameters())


def test_missing_keys_are_named():
    firl = _make("firl")
    data = _data_for(firl)
    with pytest.raises(KeyError, match="action_log_prob"):
        firl(data.exclude("action_log_prob"))
    pre = data.clone()
    pre["advantage"] = torch.zeros(*data.shape, 1)
    with pytest.raises(KeyError, match=VALUE_TARGET_QUANTILES):
        firl(pre)
    qc = _make("quantile_critic")
    with pytest.raises(KeyError, match="reward"):
        qc(data.exclude(("next", "reward")))
    cppo = _make("cppo")
    with pytest.raises(KeyError, match="advantage"):
        cppo.update_constraint(data.clone())


@pytest.mark.parametrize("name", ["quantile_critic", "firl"])
def test_make_value_estimator_paths(name):
    loss = _make(name)
    assert isinstance(loss.value_estimator, CVaRGAE)
    assert loss.value_estimator.alpha == 0.25  # taken from the loss
    loss.make_value_estimator("cvargae", gamma=0.5, lmbda=0.0, alpha=0.5)
    assert loss.value_estimator.alpha == 0.5 and float(loss.value_estimator.gamma) == 0.5
    loss.make_value_estimator(RiskValueEstimators.CVaRGAE, target="lambda_shift")
    assert loss.value_estimator.target == "lambda_shift"
    custom = CVaRGAE(gamma=0.3, lmbda=0.1, value_network=loss.critic_network)
    loss.make_value_estimator(custom)
    assert loss.value_estimator is custom
    with pytest.raises(NotImplementedError, match="not implemented"):
        loss.make_value_estimator(ValueEstimators.TD0)
    with pytest.raises(NotImplementedError, match="not implemented"):
        loss.make_value_estimator(RiskValueEstimators.NestedCVaR)  # a return critic
    # a default estimator is built on first use
    fresh = (
        QuantileCriticLoss(_qcritic(), critic_target="return")
        if name == "quantile_critic"
        else FiRLNestedLoss(_actor(), _qcritic(), critic_target="return")
    )
    fresh(_data_for(fresh) if name == "firl" else _batch())
    assert isinstance(fresh.value_estimator, CVaRGAE)
    if name == "firl":
        fresh.alpha = 0.5  # the loss's alpha reaches its estimator
        assert fresh.value_estimator.alpha == 0.5


def test_cppo_make_value_estimator_torchrl_defaults():
    loss = _make("cppo")
    data = _data_for(loss)
    for vt in (ValueEstimators.GAE, ValueEstimators.TD0, ValueEstimators.TDLambda):
        loss.make_value_estimator(vt, gamma=0.9)
        out = loss(data.clone())
        assert torch.isfinite(out["loss_objective"])
    assert isinstance(CVaRPPOLoss(_actor(), _vcritic(), threshold=0.0).value_estimator, GAE)
    loss.make_value_estimator(TD0Estimator, gamma=0.9, value_network=loss.critic_network)
    assert isinstance(loss.value_estimator, TD0Estimator)


@pytest.mark.parametrize("name", ["quantile_critic", "firl"])
@pytest.mark.parametrize("updater", [SoftUpdate, HardUpdate])
def test_target_network_with_torchrl_updaters(name, updater):
    loss = _make(name, delay_value=True)
    kw = {"eps": 0.5} if updater is SoftUpdate else {"value_network_update_interval": 1}
    up = updater(loss, **kw)
    online = loss.critic_network_params
    target = loss.target_critic_network_params
    torch.testing.assert_close(target.clone(), online.detach().clone())
    with torch.no_grad():
        for p in online.values(True, True):
            p.add_(1.0)
    before = target.clone()
    up.step()
    moved = [
        (a - b).abs().max() for a, b in zip(target.values(True, True), before.values(True, True))
    ]
    assert all(m > 0.4 for m in moved)  # half (soft, eps=.5) or all (hard) of the +1 step
    # the estimator bootstraps Z(x') from the target parameters
    data = _data_for(loss)
    with target.to_module(loss.critic_network):
        nz = loss.critic_network(data["next"].clone())[STATE_VALUE_QUANTILES]
    est_in = data.clone()
    loss.value_estimator(est_in, params=online.detach(), target_params=target)
    r, term = data["next", "reward"], data["next", "terminated"]
    torch.testing.assert_close(est_in[VALUE_TARGET_QUANTILES], r + 0.9 * (~term) * nz)


# --------------------------------------------------------------------------- CPPO


def test_trajectory_returns():
    r = torch.tensor([[1.0, 2.0, 3.0, 4.0, 5.0], [1.0, 1.0, 1.0, 1.0, 1.0]]).unsqueeze(-1)
    d = torch.zeros(2, 5, 1, dtype=torch.bool)
    d[0, 1] = d[0, 3] = True
    d[1, 4] = True
    returns, seg, fin = trajectory_returns(r, d)
    torch.testing.assert_close(returns, torch.tensor([3.0, 7.0, 5.0]))
    assert seg.tolist() == [[0, 0, 1, 1, -1], [2, 2, 2, 2, 2]]
    assert fin.tolist() == [[True, True, True, True, False], [True] * 5]
    # episode_reward (RewardSum) gives the full return of an episode begun earlier
    ep = torch.cumsum(r, 1) + torch.tensor([[10.0], [0.0]]).unsqueeze(-1)
    returns, _, _ = trajectory_returns(r, d, ep)
    torch.testing.assert_close(returns, torch.tensor([13.0, 20.0, 5.0]))


def test_cppo_penalty_once_per_trajectory_on_its_steps_only():
    loss = _make("cppo")
    loss.lagrange.fill_(2.0)
    loss.eta.fill_(0.0)
    loss.eta_initialized.fill_(True)
    B, T = 3, 8
    r = torch.zeros(B, T, 1)
    done = torch.zeros(B, T, 1, dtype=torch.bool)
    done[0, 2] = done[0, 5] = True  # row 0: returns -3 (bad), +1 (good), then unfinished
    r[0, 0:3] = -1.0
    r[0, 3:6] = torch.tensor([0.5, 0.25, 0.25]).unsqueeze(-1)
    r[0, 6:] = -5.0  # unfinished: no penalty whatever its rewards
    done[1, 7] = True  # row 1: one trajectory, return -0.8 (bad)
    r[1] = -0.1
    r[2] = 1.0  # row 2: nothing finished
    td = _data_for(loss)[:1, :1].expand(B, T).clone()
    td["next", "reward"], td["next", "done"], td["next", "terminated"] = r, done, done.clone()
    loss.value_estimator(td)
    adv_before = td["advantage"].clone()
    stats = loss.update_constraint(td)
    diff = (adv_before - td["advantage"]).squeeze(-1)
    expected = torch.zeros(B, T)
    expected[0, 0:3] = 2.0 / 0.25 * 3.0
    expected[1, :] = 2.0 / 0.25 * 0.8
    torch.testing.assert_close(diff, expected)
    torch.testing.assert_close(td["cvar_penalty"].squeeze(-1), expected)
    assert int(stats["num_trajectories"]) == 3
    # applying it twice to one batch is refused (the published bug re-applied it)
    with pytest.raises(RuntimeError, match="already been applied"):
        loss.update_constraint(td)


def test_cppo_dual_updates():
    loss = _make("cppo")  # threshold -1, alpha .25, lambda .5
    returns = torch.tensor([-4.0, -3.0, 0.0, 1.0, 1.0, 2.0, 2.0, 3.0])
    B = returns.numel()
    T = 2
    r = torch.zeros(B, T, 1)
    r[:, 1, 0] = returns
    done = torch.zeros(B, T, 1, dtype=torch.bool)
    done[:, 1] = True
    td = _data_for(loss)[:1, :1].expand(B, T).clone()
    td["next", "reward"], td["next", "done"], td["next", "terminated"] = r, done, done.clone()
    loss.value_estimator(td)
    stats = loss.update_constraint(td)
    cvar_true = cvar(returns, 0.25, tail="lower")  # mean of the two worst = -3.5
    torch.testing.assert_close(stats["cvar"], cvar_true)
    # first batch: eta initialised to the empirical VaR, where the Rockafellar-Uryasev
    # bound is tight
    torch.testing.assert_close(stats["constraint"], cvar_true)
    assert float(loss.eta) == -3.0
    # violated (-3.5 < -1): lambda grows by lr * (beta - g)
    assert float(loss.lagrange) == pytest.approx(0.5 + 0.01 * 2.5)
    # satisfied by a wide margin: lambda decreases and is projected on [0, inf)
    loss.threshold = -100.0
    for _ in range(20):
        td2 = td.exclude("cvar_penalty")
        loss.value_estimator(td2)
        loss.update_constraint(td2)
    assert float(loss.lagrange) == 0.0
    # the paper's eta gradient step: eta moves up when fewer than alpha*N returns are below
    g = _make("cppo", eta_update="gradient", eta_init=-10.0, lr_eta=0.1)
    td3 = td.exclude("cvar_penalty")
    g.value_estimator(td3)
    g.update_constraint(td3)
    assert float(g.eta) == pytest.approx(-10.0 + 0.1 * 0.5 * (1 - 0.0))


def test_cppo_forward_without_advantage_penalises_without_dual_step():
    loss = _make("cppo")
    loss.eta.fill_(10.0)
    loss.eta_initialized.fill_(True)
    data = _data_for(loss)
    lam = float(loss.lagrange)
    with_pen = loss(data.clone())
    assert float(loss.lagrange) == lam
    loss.lagrange.fill_(0.0)
    no_pen = loss(data.clone())
    # the penalty lowers every finished step's advantage, so the surrogate changes
    assert not torch.allclose(with_pen["loss_objective"], no_pen["loss_objective"])


def test_cppo_bad_args():
    with pytest.raises(ValueError, match="alpha"):
        CVaRPPOLoss(_actor(), _vcritic(), threshold=0.0, alpha=1.5)
    with pytest.raises(ValueError, match="eta_update"):
        CVaRPPOLoss(_actor(), _vcritic(), threshold=0.0, eta_update="mean")
    with pytest.raises(ValueError, match="lagrange_init"):
        CVaRPPOLoss(_actor(), _vcritic(), threshold=0.0, lagrange_init=-1.0)
    with pytest.raises(TypeError, match="threshold"):
        CVaRPPOLoss(_actor(), _vcritic())


def test_firl_rejects_value_clipping_and_bad_alpha():
    with pytest.raises(ValueError, match="clip_value"):
        FiRLNestedLoss(_actor(), _qcritic(), clip_value=0.2)
    with pytest.raises(ValueError, match="alpha"):
        FiRLNestedLoss(_actor(), _qcritic(), alpha=0.0)
    with pytest.raises(ValueError, match="kappa"):
        QuantileCriticLoss(_qcritic(), kappa=-1.0)
    # set later, alpha is validated as well (the losses skip per-call checks)
    for loss in (FiRLNestedLoss(_actor(), _qcritic()), QuantileCriticLoss(_qcritic())):
        with pytest.raises(ValueError, match="alpha"):
            loss.alpha = 1.5


# --------------------------------------------------------------------------- the chain

# s0 --safe (a=0)--> s_safe --any--> end, reward -1
# s0 --risky (a=1)--> s_risk --any--> end, reward 0 w.p. 0.9, -8 w.p. 0.1 (catastrophe)
# means: risky -0.8 > safe -1 (risk-neutral prefers risky); CVaR_0.1: risky -8 < safe -1.
P_CAT, R_CAT, R_SAFE = 0.1, -8.0, -1.0


def _chain_rollout(actor, B, gen):
    obs0 = torch.zeros(B, 3)
    obs0[:, 0] = 1
    with torch.no_grad():
        td0 = actor(TensorDict({"observation": obs0}, [B]))
    a = td0["action"]
    obs1 = torch.zeros(B, 3)
    obs1[torch.arange(B), 1 + a] = 1
    with torch.no_grad():
        td1 = actor(TensorDict({"observation": obs1}, [B]))
    cat = torch.rand(B, generator=gen) < P_CAT
    r1 = torch.where(a == 0, R_SAFE, torch.where(cat, R_CAT, 0.0))
    done = torch.zeros(B, 2, 1, dtype=torch.bool)
    done[:, 1] = True
    return TensorDict(
        {
            "observation": torch.stack([obs0, obs1], 1),
            "action": torch.stack([a, td1["action"]], 1),
            "action_log_prob": torch.stack([td0["action_log_prob"], td1["action_log_prob"]], 1),
            "next": {
                "observation": torch.stack([obs1, torch.zeros(B, 3)], 1),
                "reward": torch.stack([torch.zeros(B), r1], 1).unsqueeze(-1),
                "done": done,
                "terminated": done.clone(),
            },
        },
        [B, 2],
    )


def _train_chain(alpha, seed=0, iters=50, epochs=4, batch=128, lmbda=0.5):
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    actor = make_categorical_actor(2, in_features=3, num_cells=())
    critic = make_quantile_critic(20, in_features=3, num_cells=(32,))
    # kappa=1 (Huber): the return critic this chain was measured with (the default is now 0)
    loss = FiRLNestedLoss(
        actor, critic, alpha=alpha, entropy_coeff=0.0, critic_target="return", kappa=1.0
    )
    loss.make_value_estimator(gamma=0.99, lmbda=lmbda)
    opt = torch.optim.Adam(loss.parameters(), lr=0.03)
    for _ in range(iters):
        td = _chain_rollout(actor, batch, gen)
        with torch.no_grad():
            loss.value_estimator(td)
        for _ in range(epochs):
            out = loss(td)
            total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            opt.zero_grad()
            total.backward()
            opt.step()
    with torch.no_grad():
        logits = actor(TensorDict({"observation": torch.eye(3)[:1]}, [1]))["logits"]
        z = critic(TensorDict({"observation": torch.eye(3)}, [3]))[STATE_VALUE_QUANTILES]
    return torch.softmax(logits, -1)[0, 1].item(), z


def test_chain_design_means_and_cvar_disagree():
    """The chain the FiRL test trains on: the exact solver's mean and nested-CVaR_0.1 optima
    disagree at s0, and ``_chain_rollout`` samples the catastrophe at the designed rate."""
    from firl_torchrl.exact import value_iteration

    # states: 0 = s0, 1 = s_safe, 2 = s_risk, 3 = s_cat (pays -R_CAT), 4 = end; costs = -reward
    P = torch.zeros(5, 2, 5)
    P[0, 0, 1] = P[0, 1, 2] = 1.0
    P[1, :, 4] = 1.0
    P[2, :, 4], P[2, :, 3] = 1.0 - P_CAT, P_CAT
    P[3, :, 4] = P[4, :, 4] = 1.0
    c = torch.zeros(5, 2)
    c[1] = -R_SAFE
    c[3] = -R_CAT / 0.99  # so that the catastrophe reaches s_risk's value as R_CAT
    q = {a: -value_iteration((P, c, 0.99, a), tol=1e-12).q_values[0] for a in (1.0, 0.1)}
    assert q[1.0][1] > q[1.0][0]  # risk neutral: risky
    assert q[0.1][0] > q[0.1][1]  # nested CVaR_0.1: safe

    def scripted(action):
        def actor(td):
            n = td.batch_size[0]
            td["action"] = torch.full((n,), action, dtype=torch.long)
            td["action_log_prob"] = torch.zeros(n)
            return td

        return actor

    gen = torch.Generator().manual_seed(0)
    risky = _chain_rollout(scripted(1), 20_000, gen)["next", "reward"][:, 1, 0]
    safe = _chain_rollout(scripted(0), 1_000, gen)["next", "reward"][:, 1, 0]
    assert torch.all(safe == R_SAFE)
    assert (risky == R_CAT).float().mean().item() == pytest.approx(P_CAT, abs=0.01)
    assert risky.mean() > safe.mean()
    assert cvar(risky, 0.1, tail="lower") < cvar(safe, 0.1, tail="lower")


def test_firl_learns_risk_averse_at_alpha_01_and_risk_neutral_at_alpha_1():
    """200 updates (50 batches of 128 two-step episodes x 4 epochs), seed 0, lambda 0.5.
    Measured (seeds 0-2): P(risky) 0.004-0.010 at alpha=0.1, 0.976-0.993 at alpha=1."""
    with _one_thread():
        p_averse, z = _train_chain(alpha=0.1)
        p_neutral, _ = _train_chain(alpha=1.0)
    assert p_averse < 0.1, p_averse
    assert p_neutral > 0.9, p_neutral
    # the critic learned the catastrophic tail of s_risk and the fixed cost of s_safe
    cvar_safe = cvar(z[1], 0.1, tail="lower").item()
    cvar_risk = cvar(z[2], 0.1, tail="lower").item()
    assert cvar_risk < -4.0 and abs(cvar_safe - R_SAFE) < 0.3
    assert cvar_risk < cvar_safe
