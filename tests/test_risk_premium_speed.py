"""The premium learner's exact restructurings for speed (issue 43): what they must keep.

* no host reads of tensors in the estimator's own code (a GPU would stall on each): the checks
  that read values moved to construction (``gamma * lmbda``) or behind ``check=`` (the range of
  ``sigmoid(logit)``, a probability by construction).
"""

from __future__ import annotations

import contextlib

import pytest
import torch
from tensordict import TensorDict

from firl_torchrl.modules import make_risk_premium_critic
from firl_torchrl.objectives import RiskPremiumGAE
from firl_torchrl.objectives import value as value_mod

_HOST_READS = ("__bool__", "item", "__float__", "__int__", "tolist")


@contextlib.contextmanager
def _no_host_reads(monkeypatch):
    """Every host read of a tensor raises inside the block."""

    def boom(*args, **kwargs):
        raise AssertionError("a host read of a tensor (a device sync)")

    saved = {name: getattr(torch.Tensor, name) for name in _HOST_READS}
    for name in _HOST_READS:
        monkeypatch.setattr(torch.Tensor, name, boom)
    try:
        yield saved
    finally:
        for name, fn in saved.items():
            monkeypatch.setattr(torch.Tensor, name, fn)


def _continuous_batch(B=3, T=4, D=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    fall = torch.zeros(B, T, 1, dtype=torch.bool)
    fall[0, 2] = True
    return TensorDict(
        {
            "observation": torch.randn(B, T, D, generator=g),
            "action": torch.randn(B, T, 2, generator=g),
            "next": {
                "observation": torch.randn(B, T, D, generator=g),
                "reward": torch.randn(B, T, 1, generator=g),
                "done": fall.clone(),
                "terminated": fall.clone(),
                "task": {"fall": fall.clone()},
            },
        },
        [B, T],
    )


def test_the_estimator_reads_no_tensor_on_the_host(monkeypatch):
    """RiskPremiumGAE's own code makes no host read per call (TorchRL's GAE kernel, which
    splits the batch at ``done`` into trajectories of data-dependent length, still does:
    it runs here with the reads allowed)."""
    critic = make_risk_premium_critic(in_features=3, action_dim=2, num_cells=(8,))
    est = RiskPremiumGAE(gamma=0.9, lmbda=0.8, value_network=critic)
    expected = est(_continuous_batch())
    kernel = value_mod.vec_generalized_advantage_estimate
    with _no_host_reads(monkeypatch) as real:

        def kernel_with_reads(*args, **kwargs):
            patched = {name: getattr(torch.Tensor, name) for name in _HOST_READS}
            for name, fn in real.items():
                setattr(torch.Tensor, name, fn)
            try:
                return kernel(*args, **kwargs)
            finally:
                for name, fn in patched.items():
                    setattr(torch.Tensor, name, fn)

        monkeypatch.setattr(value_mod, "vec_generalized_advantage_estimate", kernel_with_reads)
        out = est(_continuous_batch())
    for key in ("advantage", "value_target", ("premium", "kappa"), ("premium", "target")):
        assert torch.equal(out[key], expected[key])


@pytest.mark.parametrize("gamma, lmbda, vectorised", [(0.9, 0.8, True), (0.9, 0.0, False)])
def test_the_kernel_choice_is_read_at_construction_and_after_a_load(gamma, lmbda, vectorised):
    """``gamma * lmbda == 0`` takes the loop kernel (TorchRL's vectorised one fails there): the
    product is read once, when the estimator is built or its state loaded."""
    critic = make_risk_premium_critic(in_features=3, action_dim=2, num_cells=(8,))
    est = RiskPremiumGAE(gamma=gamma, lmbda=lmbda, value_network=critic)
    assert (est._units["gamma"] * est._units["lmbda"] != 0) is vectorised
    other = RiskPremiumGAE(gamma=0.5, lmbda=0.5, value_network=critic)
    other.load_state_dict(est.state_dict())
    assert other._units == est._units
    td = est(_continuous_batch())
    torch.testing.assert_close(td["advantage"], other(_continuous_batch())["advantage"])


def _premium_loss(seed=0, **kw):
    from firl_torchrl.modules import make_tanh_normal_actor
    from firl_torchrl.objectives import FiRLLoss

    torch.manual_seed(seed)
    actor = make_tanh_normal_actor(action_dim=2, in_features=3, num_cells=(8,))
    critic = make_risk_premium_critic(in_features=3, action_dim=2, num_cells=(8,))
    return FiRLLoss(actor, critic, delay_value=True, **kw)


@pytest.mark.parametrize("functional", [False, True])
def test_a_checkpoint_of_the_functional_loss_with_torchrl_target_params_loads(functional):
    """A loss state saved before the plain target critic (functional, TorchRL's
    ``target_critic_network_params`` holding V and the head) loads into today's loss, either
    way it runs: the keys are renamed, the old target head's tensors dropped."""
    saved = _premium_loss(seed=1, functional=False)
    with torch.no_grad():
        for p in saved.target_critic_network.parameters():
            p.add_(0.25)
    old = {}
    for key, value in saved.state_dict().items():
        for new, was in (
            ("target_critic_network.", "target_critic_network_params."),
            ("actor_network.", "actor_network_params."),
            ("critic_network.", "critic_network_params."),
        ):
            if key.startswith(new):
                key = was + key[len(new) :]
                break
        old[key] = value
    old["target_critic_network_params.head_net.0.weight"] = torch.zeros(8, 5)  # the old head
    loss = _premium_loss(seed=2, functional=functional)
    assert not loss.functional or "critic_network_params.value_net.0.weight" in loss.state_dict()
    loss.load_state_dict(old)
    for a, b in zip(saved.state_dict().values(), loss.state_dict().values()):
        assert torch.equal(a, b)


def test_a_copied_loss_loads_its_own_state():
    """The old-key hook reads the loss it is called on (a deepcopy loads into itself)."""
    import copy

    loss = _premium_loss(seed=3, functional=False)
    other = copy.deepcopy(loss)
    with torch.no_grad():
        for p in other.parameters():
            p.add_(1.0)
    other.load_state_dict(loss.state_dict())
    for a, b in zip(loss.state_dict().values(), other.state_dict().values()):
        assert torch.equal(a, b)
