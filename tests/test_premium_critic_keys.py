"""The premium critic as TensorDict modules (issue 45 item 4): every declared out_key is written
by the module that declares it, ``set_keys`` on a head key reaches the loss and the estimator
alike, and a state_dict saved before the change loads and gives the same outputs."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from firl_torchrl.keys import PREMIUM_EVENT_LOGIT, PREMIUM_Y_EVENT, PREMIUM_Y_OTHER
from firl_torchrl.modules import make_categorical_actor, make_risk_premium_critic
from firl_torchrl.objectives import FiRLLoss, RiskPremiumGAE

DATA = Path(__file__).parent / "data"
DEFAULT_HEAD = [PREMIUM_EVENT_LOGIT, PREMIUM_Y_OTHER, PREMIUM_Y_EVENT]


def _batch(B=3, T=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    fall = torch.rand(B, T, 1, generator=g) < 0.3
    return TensorDict(
        {
            "observation": torch.randn(B, T, 3, generator=g),
            "action": torch.randint(2, (B, T), generator=g),
            "action_log_prob": torch.full((B, T), -0.7),
            "next": {
                "observation": torch.randn(B, T, 3, generator=g),
                "reward": torch.randn(B, T, 1, generator=g),
                "done": fall.clone(),
                "terminated": fall.clone(),
                "task": {"fall": fall.clone()},
            },
        },
        [B, T],
    )


def _critic(**kw):
    torch.manual_seed(0)
    return make_risk_premium_critic(
        in_features=3, num_actions=2, num_cells=(8,), last_layer_gain=1.0, **kw
    )


def _loss(functional=True):
    torch.manual_seed(1)
    actor = make_categorical_actor(2, in_features=3, num_cells=(8,))
    loss = FiRLLoss(
        actor,
        _critic(event_net="separate", event_fourier_features=2),
        delay_value=True,
        target_head=True,
        functional=functional,
    )
    loss.make_value_estimator(gamma=0.9, lmbda=0.8)
    return loss


@pytest.mark.parametrize("target", [False, True])
def test_every_declared_out_key_is_written_by_the_module_that_declares_it(target):
    critic = _critic()
    if target:
        critic = critic.target_copy(head=True)
    td = _batch()[:, 0].select("observation", "action")
    for module in (critic, critic.head):
        out = module(td.select(*module.in_keys).clone())
        assert set(out.keys(True, True)) == {*module.in_keys, *module.out_keys}, module
    assert critic.out_keys == ["state_value"] and critic.head.out_keys == DEFAULT_HEAD
    assert critic.head_keys == DEFAULT_HEAD and critic.head.in_keys == ["observation", "action"]
    # the head holds no parameters: the critic's state_dict keys are value_net.* and head_net.*
    assert not list(critic.head.parameters())
    assert {k.split(".")[0] for k in critic.state_dict()} == {"value_net", "head_net"}


@pytest.mark.parametrize("functional", [True, False])
def test_loss_set_keys_on_a_head_key_reaches_the_head_the_loss_and_the_estimator(functional):
    ref, moved = _loss(functional), _loss(functional)
    new = {"event_logit": "logit", "y_other": ("mine", "other"), "y_event": "y_ev"}
    moved.set_keys(**new)
    for net in (moved.critic_network, moved.target_critic_network):
        assert net.head.out_keys == list(new.values())
    est = moved.value_estimator
    assert [getattr(est.tensor_keys, n) for n in new] == list(new.values())
    # the head writes the new keys (and not the old ones) ...
    td = _batch()
    with moved._critic_params():
        out = moved.critic_network.head(td.select("observation", "action"))
    assert all(out.get(k, None) is not None for k in new.values())
    assert all(out.get(k, None) is None for k in DEFAULT_HEAD)
    # ... and the estimator and the loss read them there: the same numbers as the defaults
    a, b = ref.value_estimator(td.clone()), est(td.clone())
    for key in ("advantage", "value_target", ("premium", "kappa"), ("premium", "target")):
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    out_a, out_b = ref(a), moved(b)
    for key in ("loss_objective", "loss_critic", "loss_premium", "event_prob"):
        torch.testing.assert_close(out_a[key], out_b[key], rtol=0, atol=0)
    # a round trip back to the defaults
    moved.set_keys(
        event_logit=PREMIUM_EVENT_LOGIT, y_other=PREMIUM_Y_OTHER, y_event=PREMIUM_Y_EVENT
    )
    assert moved.critic_network.head.out_keys == DEFAULT_HEAD


def test_estimator_set_keys_on_a_head_key_reads_where_the_head_writes():
    critic = _critic()
    ref = RiskPremiumGAE(gamma=0.9, lmbda=0.8, value_network=copy.deepcopy(critic), alpha=0.2)
    est = RiskPremiumGAE(gamma=0.9, lmbda=0.8, value_network=critic, alpha=0.2)
    est.set_keys(y_event="y_ev")
    assert critic.head.out_keys == [PREMIUM_EVENT_LOGIT, PREMIUM_Y_OTHER, "y_ev"]
    assert "y_ev" in critic.head(_batch().select("observation", "action")).keys()
    td = _batch()
    torch.testing.assert_close(ref(td.clone())["advantage"], est(td.clone())["advantage"])
    torch.testing.assert_close(ref.premium(td), est.premium(td), rtol=0, atol=0)


def test_the_loss_and_the_estimator_read_the_head_where_a_critic_writes_it():
    """A critic whose head writes other keys: the loss and its estimator take them."""
    critic = _critic()
    critic.set_head_keys(event_logit="logit")
    loss = FiRLLoss(make_categorical_actor(2, in_features=3, num_cells=(8,)), critic)
    loss.make_value_estimator(gamma=0.9, lmbda=0.8)
    assert loss.tensor_keys.event_logit == "logit"
    assert loss.value_estimator.tensor_keys.event_logit == "logit"
    td = loss.value_estimator(_batch())
    assert float(loss(td)["loss_premium"]) > 0


@pytest.mark.parametrize("functional", [False, True])
def test_a_state_dict_saved_before_the_head_module_loads_with_the_same_outputs(functional):
    """``data/premium_loss_before_item4.pt``: a premium loss's state_dict (separate event head
    with Fourier features, a target critic with a head) and its critic's outputs on a fixed
    input, written by the code before the head became a module; it loads strictly into
    today's loss and the critic gives the very same numbers."""
    saved = torch.load(DATA / "premium_loss_before_item4.pt", weights_only=False)
    saved = saved[f"functional={functional}"]
    actor = make_categorical_actor(2, in_features=3, num_cells=(4,))
    critic = make_risk_premium_critic(
        in_features=3,
        num_actions=2,
        num_cells=(4,),
        event_net="separate",
        event_fourier_features=2,
        event_fourier_scale=4.0,
    )
    loss = FiRLLoss(actor, critic, delay_value=True, target_head=True, functional=functional)
    assert list(loss.state_dict()) == list(saved["state_dict"])
    loss.load_state_dict(saved["state_dict"], strict=True)
    td = TensorDict(saved["input"], [5])
    with torch.no_grad(), loss._critic_params():
        v = critic(td.clone())["state_value"]
        head = critic.head(td.clone())
    assert torch.equal(v, saved["V"])
    for key, value in saved["head"].items():
        assert torch.equal(head.get(key), value), key
