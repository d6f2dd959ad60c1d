"""The risk-premium learner: RiskPremiumCritic, RiskPremiumGAE, FiRLLoss.

Component checks (TorchRL's LossModule bar, DESIGN.md) and the learned checks on small
tabular MDPs (T1, corridors) through :func:`firl_torchrl.recipes.tabular.train_tabular_premium`.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives.value.functional import generalized_advantage_estimate

from firl_torchrl.exact import corridor, three_state_example
from firl_torchrl.modules import make_categorical_actor, make_risk_premium_critic
from firl_torchrl.objectives import FiRLLoss, RiskPremiumGAE, RiskValueEstimators
from firl_torchrl.objectives.premium import premium_head_loss
from firl_torchrl.recipes import checkpoint as ckpts
from firl_torchrl.recipes.tabular import premium_report, train_tabular_premium
from firl_torchrl.risk.premium import two_point_kappa


def _batch(B=3, T=4, D=3, fall_at=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    fall = torch.zeros(B, T, 1, dtype=torch.bool)
    if fall_at is not None:
        fall[fall_at] = True
    return TensorDict(
        {
            "observation": torch.randn(B, T, D, generator=g),
            "action": torch.randint(2, (B, T), generator=g),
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


def _modules(alpha=0.1, **kw):
    torch.manual_seed(0)
    actor = make_categorical_actor(2, in_features=3, num_cells=(8,))
    critic = make_risk_premium_critic(
        in_features=3, num_actions=2, num_cells=(8,), last_layer_gain=1.0
    )
    loss = FiRLLoss(actor, critic, alpha=alpha, **kw)
    loss.make_value_estimator(gamma=0.9, lmbda=0.8)
    return actor, critic, loss


def test_estimator_is_torchrl_gae_on_the_premium_adjusted_reward():
    _, critic, loss = _modules()
    td = _batch(fall_at=(0, 2))
    est = loss.value_estimator
    assert (
        isinstance(est, RiskPremiumGAE)
        and loss.default_value_estimator is RiskValueEstimators.PremiumGAE
    )
    est(td)
    with torch.no_grad():
        v = critic.head(critic(td.select("observation", "action").clone()))
        nv = critic.value_net(td["next", "observation"])
        kappa = two_point_kappa(
            torch.sigmoid(v["premium", "event_logit"]),
            v["premium", "y_event"],
            v["premium", "y_other"],
            0.1,
        )
        adv, ret = generalized_advantage_estimate(
            0.9,
            0.8,
            v["state_value"],
            nv,
            td["next", "reward"] + kappa,
            done=td["next", "done"],
            terminated=td["next", "terminated"],
            time_dim=1,
        )
    torch.testing.assert_close(td["premium", "kappa"], kappa)
    torch.testing.assert_close(td["advantage"], adv)
    torch.testing.assert_close(td["value_target"], ret)
    y = td["next", "reward"] + 0.9 * (~td["next", "terminated"]).float() * nv
    torch.testing.assert_close(td["premium", "target"], y)
    assert (td["premium", "kappa"] <= 0).all()


def test_alpha_one_is_gae_on_the_reward():
    _, critic, loss = _modules(alpha=1.0)
    td = _batch()
    loss.value_estimator(td)
    assert torch.equal(td["premium", "kappa"], torch.zeros_like(td["premium", "kappa"]))


def test_the_head_reads_a_target_critic_for_its_targets_only():
    _, critic, loss = _modules(delay_value=True)
    assert loss.target_critic_network.head_net is None  # V' only
    with torch.no_grad():
        for p in loss.target_critic_network.parameters():
            p.add_(1.0)
    td = _batch()
    loss.value_estimator(td, **loss.target_estimator_kwargs())
    td2 = _batch()
    loss.value_estimator(td2)
    torch.testing.assert_close(td["advantage"], td2["advantage"])  # GAE: the online V
    assert not torch.allclose(td["premium", "target"], td2["premium", "target"])


def test_premium_params_target_reads_kappa_from_the_target_head():
    """premium_params='target': kappa (and so the advantage) from the target critic's head,
    V and its bootstrap from the online critic; the default reads the online head."""
    _, critic, loss = _modules(delay_value=True, target_head=True)
    est = loss.value_estimator
    with torch.no_grad():
        for p in loss.target_critic_network.parameters():
            p.add_(0.5)
    online = _batch()
    est(online, **loss.target_estimator_kwargs())
    est.premium_params = "target"
    target = _batch()
    est(target, **loss.target_estimator_kwargs())
    with torch.no_grad():
        h = loss.target_critic_network.head(_batch().select("observation", "action"))
    kappa = two_point_kappa(
        torch.sigmoid(h["premium", "event_logit"]),
        h["premium", "y_event"],
        h["premium", "y_other"],
        0.1,
    )
    torch.testing.assert_close(target["premium", "kappa"], kappa)
    assert not torch.allclose(online["premium", "kappa"], target["premium", "kappa"])
    torch.testing.assert_close(target["state_value"], online["state_value"])  # the online V
    torch.testing.assert_close(target["premium", "target"], online["premium", "target"])
    with pytest.raises(ValueError, match=r"premium_params='target'.*delay_value=True"):
        est(_batch())
    _, _, v_only = _modules(delay_value=True)
    with pytest.raises(ValueError, match=r"keeps V only.*target_head=True"):
        est(_batch(), **v_only.target_estimator_kwargs())
    with pytest.raises(ValueError, match=r"premium_params='targte' must be 'online'"):
        RiskPremiumGAE(gamma=0.9, lmbda=0.8, value_network=critic, premium_params="targte")


def test_loss_outputs_gradients_and_reductions():
    actor, critic, loss = _modules()
    td = _batch(fall_at=(1, 1))
    with torch.no_grad():
        actor(td)
    loss.value_estimator(td)
    out = loss(td.reshape(-1))
    assert {"loss_objective", "loss_critic", "loss_entropy", "loss_premium"} <= set(out.keys())
    assert not any(k.startswith("loss") for k in ("kappa", "event_prob"))
    # gradients: the head only from loss_premium, V only from loss_critic, the actor only
    # from the objective and the entropy
    out["loss_premium"].backward(retain_graph=True)
    assert all(p.grad is None for p in actor.parameters())
    assert all(p.grad is None for p in critic.value_net.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in critic.head_net.parameters())
    for p in loss.parameters():
        p.grad = None
    out["loss_critic"].backward(retain_graph=True)
    assert all(p.grad is None for p in critic.head_net.parameters())
    assert all(p.grad is None for p in actor.parameters())
    loss.reduction = "none"
    per = loss(td.reshape(-1))
    assert per["loss_premium"].shape == (12,)
    loss.reduction = "sum"
    total = float(loss(td.reshape(-1))["loss_premium"])
    assert total == pytest.approx(float(per["loss_premium"].sum()), rel=1e-5)


def test_head_loss_is_bce_plus_branch_least_squares():
    logit = torch.tensor([[0.0], [2.0]])
    y_other, y_event = torch.tensor([[1.0], [1.0]]), torch.tensor([[-5.0], [-5.0]])
    y = torch.tensor([[3.0], [-4.0]])
    e = torch.tensor([[False], [True]])
    got = premium_head_loss(logit, y_other, y_event, y, e)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logit, e.float(), reduction="none")
    torch.testing.assert_close(got, bce + torch.tensor([[0.5 * 4.0], [0.5 * 1.0]]))


def test_set_keys_state_dict_and_a_repeatable_call():
    actor, critic, loss = _modules(delay_value=True)
    with pytest.raises(ValueError):
        loss.set_keys(not_a_key="x")
    loss.set_keys(event="terminated")
    assert loss.value_estimator.tensor_keys.event == "terminated"
    assert ("next", "terminated") in loss.in_keys
    loss.set_keys(event=("task", "fall"))
    _, _, other = _modules(delay_value=True)
    with torch.no_grad():
        for p in other.parameters():
            p.add_(0.3)
    other.load_state_dict(loss.state_dict())
    for a, b in zip(loss.parameters(), other.parameters()):
        assert torch.equal(a, b)
    td = _batch()
    with torch.no_grad():
        actor(td)
    loss.value_estimator(td)
    flat = td.reshape(-1)
    torch.manual_seed(1)
    a = loss(flat)
    torch.manual_seed(1)
    b = other(flat.clone())
    for k in ("loss_objective", "loss_critic", "loss_premium"):
        torch.testing.assert_close(a[k], b[k])


def test_bad_input_names_the_parameter_and_the_fix():
    actor = make_categorical_actor(2, in_features=3, num_cells=(8,))
    critic = make_risk_premium_critic(in_features=3, num_actions=2, num_cells=(8,))
    for alpha in (0.0, 1.5, -1.0):
        with pytest.raises(ValueError, match="alpha"):
            FiRLLoss(actor, critic, alpha=alpha)
    loss = FiRLLoss(actor, critic, alpha=0.1)
    for lmbda in (-0.1, 1.1):
        with pytest.raises(ValueError, match="lmbda must be a scalar in \\[0, 1\\]"):
            loss.make_value_estimator(gamma=0.99, lmbda=lmbda)
    with pytest.raises(ValueError, match="alpha"):
        loss.alpha = 2.0
    # a head that does not fit the action spec
    wide = make_risk_premium_critic(in_features=3, num_actions=3, num_cells=(8,))
    td = TensorDict({"observation": torch.randn(4, 3), "action": torch.full((4,), 3)}, [4])
    with pytest.raises(ValueError, match="num_actions=3.*action_spec"):
        wide.head(td)
    cont = make_risk_premium_critic(in_features=3, action_dim=2, num_cells=(8,))
    with pytest.raises(ValueError, match="action_dim=2.*width 5"):
        cont.head(TensorDict({"observation": torch.randn(4, 3), "action": torch.randn(4, 5)}, [4]))
    with pytest.raises(ValueError, match="exactly one of action_spec"):
        make_risk_premium_critic(in_features=3)
    with pytest.raises(TypeError, match="RiskPremiumCritic"):
        FiRLLoss(actor, None, alpha=0.1)
    # another critic is the old FiRLLoss's (the nested learner) for one release, with a warning
    with pytest.warns(DeprecationWarning, match="takes a RiskPremiumCritic"):
        FiRLLoss(actor, make_categorical_actor(2, in_features=3), alpha=0.1)
    # the event flag missing
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)
    td = _batch()
    del td["next", "task"]
    with pytest.raises(KeyError, match="set_keys\\(event='terminated'\\)"):
        loss.value_estimator(td)


def test_the_head_takes_the_env_action_spec():
    from torchrl.data import Bounded, Categorical

    c = make_risk_premium_critic(in_features=3, action_spec=Categorical(n=4, shape=()))
    assert c.num_actions == 4
    c = make_risk_premium_critic(in_features=3, action_spec=Bounded(-1, 1, shape=(2,)))
    assert c.action_dim == 2


# ------------------------------------------------------------------------ learned checks


@pytest.mark.long  # minutes: make test-long (docs/risk_measurements.md has the measured times)
def test_t1_three_state_example_safe_at_alpha_01_risky_at_alpha_1():
    """T1 with the premium learner, 3 of 3 seeds (exact: nested CVaR_0.1 risky 4.99 vs safe
    7.99; mean 9.49 vs 7.99). Budget: 80 iterations x 64 envs x 16 steps, 8 full-batch
    epochs, lr 1e-2. Measured: P(safe) 0.981-0.999, V(s0) 7.95-7.99 at alpha 0.1; at 40
    iterations seed 0 still had P(safe) 0.65: the premium of the action the actor leaves is
    learned only from the few samples it still gets."""
    mdp = three_state_example()
    for seed in range(3):
        kw = dict(seed=seed, iterations=80, num_envs=64, steps=16, lr=1e-2)
        averse = premium_report(train_tabular_premium(mdp, alpha=0.1, **kw), mdp)
        neutral = premium_report(train_tabular_premium(mdp, alpha=1.0, **kw), mdp)
        assert averse["probs"][0, 1] > 0.9, (seed, averse["probs"][0])
        assert neutral["probs"][0, 0] > 0.9, (seed, neutral["probs"][0])
        assert averse["value"][0].item() == pytest.approx(7.99, rel=0.05)


def _corridor_run(length, seed, **kw):
    mdp = corridor(length=length)
    start = torch.zeros_like(mdp.start)
    start[0] = start[1] = 0.5  # half the episodes start at the entry: the corridor stays visited
    explore = dataclasses.replace(mdp, start=start)
    return mdp, premium_report(train_tabular_premium(explore, alpha=0.1, seed=seed, **kw), mdp)


#: the corridor budget of every length (the T2 test of the one-step learner uses 60 x 512 x 16)
CORRIDOR_BUDGET = dict(iterations=30, num_envs=128, steps=32, minibatches=4, lr=1e-2)


@pytest.mark.long  # minutes: make test-long (docs/risk_measurements.md has the measured times)
@pytest.mark.parametrize(
    ("length", "hazard"),
    # hazards where the mean optimum takes the corridor and the nested CVaR_0.1 optimum the
    # side path (exact fork action values in the docstring)
    # (40 steps is not met at this budget: docs/risk_measurements.md)
    [(10, 0.01), (20, 0.002)],
)
def test_corridors_take_the_side_path_at_one_budget(length, hazard):
    """T2 and a corridor twice as long, one budget (``CORRIDOR_BUDGET``).

    Exact fork values (corridor, side), gamma 0.99: L=10, h=0.01: nested 7.218 / 9.966, mean
    10.059 / 9.966; L=20, h=0.002: nested 16.081 / 18.527, mean 18.701 / 18.527. The event
    prior is
    ``sigmoid(-9) = 1.2e-4``, below every hazard, so the prior does not push the actor towards
    the side path. 3 of 3 seeds.
    """
    mdp = corridor(length=length, hazard=hazard)
    q_nested = -mdp.solve(0.99, 0.1, tol=1e-10).q_values[0]
    q_mean = -mdp.solve(0.99, 1.0, tol=1e-10).q_values[0]
    assert q_nested[1] > q_nested[0] and q_mean[0] > q_mean[1]
    start = torch.zeros_like(mdp.start)
    start[0] = start[1] = 0.5  # half the episodes start at the entry: the corridor stays visited
    explore = dataclasses.replace(mdp, start=start)
    for seed in range(3):
        run = train_tabular_premium(
            explore, alpha=0.1, seed=seed, event_logit_init=-9.0, **CORRIDOR_BUDGET
        )
        rep = premium_report(run, mdp)
        assert rep["probs"][0, 1] > 0.9, (length, seed, rep["probs"][0])


def test_kappa_is_zero_on_deterministic_transitions():
    """No transition randomness (a corridor without hazard): the learned premium on the
    visited pairs is 0 within 1% of the per-step reward scale (1), 3 of 3 seeds. Measured
    (20 iterations): -7e-5 .. -9e-5."""
    mdp = corridor(length=5, hazard=0.0)
    pi = torch.full((mdp.num_states, 2), 0.5, dtype=torch.float64)
    for seed in range(3):
        run = train_tabular_premium(
            mdp,
            alpha=0.1,
            seed=seed,
            iterations=10,
            num_envs=64,
            steps=16,
            minibatches=4,
            lr=1e-2,
            fixed_policy=pi,
        )
        rep = premium_report(run, mdp)
        w = run.counts.double()
        mean_kappa = float((w * rep["kappa"]).sum() / w.sum())
        assert abs(mean_kappa) < 0.01 * 1.0, (seed, mean_kappa)


def test_a_target_head_needs_a_target_critic():
    actor = make_categorical_actor(2, in_features=3, num_cells=(8,))
    critic = make_risk_premium_critic(in_features=3, num_actions=2, num_cells=(8,))
    with pytest.raises(ValueError, match="target_head=True .* needs delay_value=True"):
        FiRLLoss(actor, critic, target_head=True)
    FiRLLoss(actor, critic, delay_value=True, functional=False)  # fine


@pytest.mark.long  # minutes: make test-long (docs/risk_measurements.md has the measured times)
def test_lattice_critic_and_deterministic_kappa_one_hot():
    """The contour lattice (cell 0.5, shaped), one-hot state features, from scratch (actor
    on), 3 of 3 seeds: the learned V(start) is within 5% of the exact nested value of the
    learner's own final (greedy) policy (``TabularMDP.evaluate``), and the visit-weighted mean
    learned kappa on deterministic pairs is within 1% of the per-move reward scale (mean
    |r| = 0.34) of 0. Budget: 30 it x 256 envs x 32 steps, 8 epochs x 8 minibatches, lr 1e-2
    (``studies/risk_premium_lattice.py scratch --onehot --lr 1e-2``). With the lattice's
    4-D features (x, y, goal offset) neither holds at this budget (docs/risk_measurements.md)."""
    from firl_torchrl.exact.directional_lattice import directional_lattice

    mdp = directional_lattice(cell=0.5, reward="shaped")
    gamma = mdp.info["gamma"]
    mdp = dataclasses.replace(mdp, features=None)
    s0 = int(mdp.start.argmax())
    live = ~mdp.terminal
    det = (mdp.probs.max(-1).values > 1 - 1e-12) & live[:, None]
    scale = float(mdp.reward[live].abs().mean())
    for seed in range(3):
        run = train_tabular_premium(
            mdp,
            alpha=0.1,
            gamma=gamma,
            seed=seed,
            iterations=30,
            num_envs=256,
            steps=32,
            minibatches=8,
            lr=1e-2,
        )
        rep = premium_report(run, mdp)
        own = mdp.evaluate(rep["greedy"], gamma, episodes=16, alpha=0.1)["nested_value"]
        assert rep["value"][s0].item() == pytest.approx(own, rel=0.05), seed
        w = run.counts.double() * det
        k_det = float((w * rep["kappa"].double()).sum() / w.sum())
        assert abs(k_det) < 0.01 * scale, (seed, k_det)


# ------------------------------------------------------------------ the event head's options
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from firl_torchrl.modules import RandomFourierFeatures, TwoPartEventHead  # noqa: E402


@settings(max_examples=60, deadline=None)
@given(p=st.floats(1e-4, 0.5), w=st.floats(1.0, 200.0))
def test_the_weighted_head_loss_is_minimised_at_the_calibrated_logit(p, w):
    """Prior correction: E[loss] over e ~ Bernoulli(p) has its minimum at l = logit(p)
    whatever the event weight w (the derivative vanishes there and is increasing)."""
    zero = torch.zeros(1, dtype=torch.float64)

    def expected(logit):
        one, nil = torch.ones(1, dtype=torch.float64), zero
        return p * premium_head_loss(logit, zero, zero, zero, one, w) + (1 - p) * premium_head_loss(
            logit, zero, zero, zero, nil, w
        )

    star = torch.logit(torch.tensor([p], dtype=torch.float64))
    for shift, sign in ((0.0, 0), (-0.5, -1), (0.5, 1)):
        logit = (star + shift).requires_grad_()
        (grad,) = torch.autograd.grad(expected(logit).sum(), logit)
        if sign == 0:
            assert abs(float(grad)) < 1e-9
        else:
            assert sign * float(grad) > 0


def test_event_weight_one_is_plain_bce_and_bad_weights_name_the_fix():
    g = torch.Generator().manual_seed(0)
    logit, y, yo, ye = (torch.randn(6, 1, generator=g) for _ in range(4))
    e = torch.tensor([[1.0], [0.0], [0.0], [1.0], [0.0], [0.0]])
    torch.testing.assert_close(
        premium_head_loss(logit, yo, ye, y, e, 1.0), premium_head_loss(logit, yo, ye, y, e)
    )
    actor = make_categorical_actor(2, in_features=3, num_cells=(8,))
    critic = make_risk_premium_critic(in_features=3, num_actions=2, num_cells=(8,))
    for bad in (0.5, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="event_weight must be a finite number >= 1"):
            FiRLLoss(actor, critic, event_weight=bad)


def test_separate_event_head_with_fourier_features():
    kwargs = dict(
        in_features=3,
        num_actions=2,
        event_net="separate",
        event_fourier_features=16,
        event_fourier_scale=4.0,
        event_activation="relu",
        seed=3,
    )
    critic = make_risk_premium_critic(**kwargs)
    assert isinstance(critic.head_net, TwoPartEventHead)
    rff = critic.head_net.classifier[0]
    assert isinstance(rff, RandomFourierFeatures) and rff.B.shape == (3, 16)
    # the frequencies are a buffer: saved, loaded, and drawn from the seed
    again = make_risk_premium_critic(**kwargs)
    torch.testing.assert_close(again.head_net.classifier[0].B, rff.B)
    assert "head_net.classifier.0.B" in critic.state_dict()
    td = TensorDict({"observation": torch.randn(5, 3), "action": torch.arange(5) % 2}, [5])
    out = critic.head(critic(td))
    assert out["premium", "event_logit"].shape == (5, 1)
    # the prior p = sigmoid(-5) at init, as for the shared head
    torch.testing.assert_close(critic.head_net.classifier[1][-1].bias, torch.tensor([-5.0]))
    # the classifier's weights are its own: its gradient does not reach the y regressor
    loss = critic.head(td.clone())["premium", "event_logit"].sum()
    loss.backward()
    assert all(p.grad is None or not p.grad.any() for p in critic.head_net.regressor.parameters())
    assert any(
        p.grad.abs().sum() > 0
        for p in critic.head_net.classifier.parameters()
        if p.grad is not None
    )
    # a training step through the loss module
    actor, _, _ = _modules()
    lm = FiRLLoss(actor, critic, alpha=0.1, event_weight=10.0)
    lm.make_value_estimator(gamma=0.9, lmbda=0.8)
    batch = _batch(fall_at=(1, 3))
    with torch.no_grad():
        actor(batch)
    out = lm(batch)
    assert torch.isfinite(out["loss_premium"])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"event_net": "split"}, "event_net must be 'shared' or 'separate'"),
        ({"event_fourier_features": 8}, "needs event_net='separate'"),
        ({"event_net": "separate", "event_fourier_features": -1}, "event_fourier_features must"),
        ({"event_net": "separate", "event_activation": "gelu"}, "event_activation must be one"),
        (
            {"event_net": "separate", "event_fourier_features": 4, "event_fourier_scale": 0.0},
            "scale must be a positive number",
        ),
    ],
)
def test_bad_event_head_options_name_the_parameter(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_risk_premium_critic(in_features=3, num_actions=2, **kwargs)


def test_event_memory_stores_batches_replays_them_and_is_saved():
    from firl_torchrl.objectives import EventReplayHook
    from firl_torchrl.objectives.hooks import batch_hooks, run_batch_hooks

    actor, _, _ = _modules()
    critic = make_risk_premium_critic(in_features=3, num_actions=2, num_cells=(8,))
    loss = FiRLLoss(actor, critic, alpha=0.1, event_replay=30, event_replay_batch=7)
    loss.make_value_estimator(gamma=0.9, lmbda=0.8)
    (hook,) = batch_hooks(loss)
    assert isinstance(hook, EventReplayHook)
    batch = _batch(fall_at=(1, 3))
    with torch.no_grad():
        actor(batch)
        loss.value_estimator(batch)
    assert run_batch_hooks((hook,), batch, 0) == {"event_memory": 12.0}
    assert run_batch_hooks((hook,), batch, 1) == {}  # later epochs add nothing
    for _ in range(3):  # capacity 30: the oldest go first
        hook.on_batch(batch, 0)
    assert len(loss.event_memory) == 30
    stored = loss.event_memory[:]
    # each stored pair is a pair of the batch with its own event flag
    truth = {
        tuple(o.tolist()): bool(e)
        for o, e in zip(
            batch["observation"].reshape(-1, 3), batch["next", "task", "fall"].reshape(-1)
        )
    }
    assert stored["event"].shape == (30, 1) and stored["event"].any()
    for o, e in zip(stored["observation"], stored["event"].reshape(-1)):
        assert truth[tuple(o.tolist())] == bool(e)
    out = loss(batch)
    assert "loss_event_replay" in out.keys() and out["loss_event_replay"] > 0
    out["loss_event_replay"].backward()
    assert any(
        p.grad is not None and p.grad.abs().sum() > 0
        for p in loss.critic_network_params.values(True, True)
    )
    # the memory travels with the loss's state_dict (a resumed run keeps it)
    fresh = FiRLLoss(actor, critic, alpha=0.1, event_replay=30, event_replay_batch=7)
    fresh.load_state_dict(loss.state_dict())
    assert len(fresh.event_memory) == 30
    torch.testing.assert_close(fresh.event_memory[:]["observation"], stored["observation"])
    # no memory: no hook and no replay term
    plain = FiRLLoss(actor, critic, alpha=0.1)
    assert batch_hooks(plain) == () and "loss_event_replay" not in plain.out_keys
    with pytest.raises(RuntimeError, match="event_replay > 0"):
        plain.remember_events(batch)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="event_replay must be an int >= 0"):
            FiRLLoss(actor, critic, event_replay=bad)
    with pytest.raises(ValueError, match="event_replay_batch must be an int >= 1"):
        FiRLLoss(actor, critic, event_replay=10, event_replay_batch=0)


@pytest.mark.parametrize("writer", ["fifo", "reservoir"])
def test_firl_recipe_trains_with_an_event_memory_and_resumes_it(tmp_path, writer):
    from firl_torchrl.recipes import compose, train

    tiny = [
        "task.num_envs=8",
        "collector.frames_per_batch=64",
        "ppo.mini_batch_size=32",
        "ppo.epochs=2",
        "hidden=[16,16]",
        "progress=false",
    ]
    head = [
        "method.event_head.net=separate",
        "method.event_head.fourier_features=8",
        "method.event_head.fourier_scale=4.0",
        "method.loss.event_weight=30",
        "method.loss.event_replay=1000",
        "method.loss.event_replay_batch=16",
        f"method.loss.event_replay_writer={writer}",
    ]
    cfg = compose(["method=firl", f"run_dir={tmp_path}", "max_iterations=2", *tiny, *head])
    res = train(cfg)
    row = res.history[-1]
    assert row["train/event_memory"] == 128.0 and row["train/loss_event_replay"] > 0
    # the checkpoint carries the memory: a loss rebuilt from it holds the 128 stored pairs
    from firl_torchrl.recipes.train import build_modules

    _, _, rebuilt, _ = build_modules(cfg, 0)
    assert len(rebuilt.event_memory) == 0
    rebuilt.load_state_dict(ckpts.load_checkpoint(tmp_path)["loss"])
    assert len(rebuilt.event_memory) == 128
    if writer == "reservoir":  # (and the reservoir's count of pairs seen, for its draws)
        assert rebuilt.event_memory.writer.seen == 128


def _reservoir(capacity: int, seed: int = 0):
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from firl_torchrl.objectives import ReservoirWriter

    return ReplayBuffer(storage=LazyTensorStorage(capacity), writer=ReservoirWriter(seed=seed))


def _ticks(start: int, n: int) -> TensorDict:
    return TensorDict({"t": torch.arange(start, start + n)}, [n])


def test_reservoir_keeps_a_uniform_sample_of_every_item_written():
    # 400 items in batches of 50 into 40 slots, over 400 writer seeds: each item stays with
    # probability 40/400 = 0.1, whatever its age (a round-robin buffer keeps only the last 40)
    kept = torch.zeros(400)
    for seed in range(400):
        rb = _reservoir(40, seed)
        for b in range(8):
            rb.extend(_ticks(50 * b, 50))
        assert len(rb) == 40 and rb.writer.seen == 400
        t = rb[:]["t"]
        assert len(set(t.tolist())) == 40  # no item twice
        kept[t] += 1
    share = kept.view(8, 50).mean(1) / 400  # per batch of 50 items: 0.1 each
    # 20,000 Bernoulli(0.1) draws per batch: sd 0.0021; 0.015 is 7 sd
    torch.testing.assert_close(share, torch.full((8,), 0.1), atol=0.015, rtol=0)


def test_reservoir_fills_in_order_then_matches_one_by_one_writes():
    rb = _reservoir(10)
    rb.extend(_ticks(0, 6))
    assert rb[:]["t"].tolist() == list(range(6))  # room: the items go in order
    # a batch written at once keeps what the same items written one by one keep (the same
    # draws; a slot drawn twice in a batch keeps the later item)
    one, many = _reservoir(10, 3), _reservoir(10, 3)
    one.extend(_ticks(0, 10))
    many.extend(_ticks(0, 10))
    many.extend(_ticks(10, 300))
    for i in range(10, 310):
        one.add(TensorDict({"t": torch.tensor(i)}, []))
    assert one[:]["t"].tolist() == many[:]["t"].tolist()


def test_reservoir_state_dict_resumes_the_same_draws():
    a = _reservoir(20, 1)
    a.extend(_ticks(0, 100))
    b = _reservoir(20, 99)
    b.load_state_dict(a.state_dict())
    assert b.writer.seen == 100 and b[:]["t"].tolist() == a[:]["t"].tolist()
    a.extend(_ticks(100, 100))
    b.extend(_ticks(100, 100))
    assert b[:]["t"].tolist() == a[:]["t"].tolist()


def test_event_memory_writer_option():
    from firl_torchrl.objectives import ReservoirWriter

    actor, _, _ = _modules()
    critic = make_risk_premium_critic(in_features=3, num_actions=2, num_cells=(8,))
    loss = FiRLLoss(actor, critic, event_replay=30, event_replay_writer="reservoir")
    assert isinstance(loss.event_memory.writer, ReservoirWriter)
    batch = _batch(fall_at=(1, 3))
    with torch.no_grad():
        actor(batch)
    for _ in range(5):  # 60 pairs into 30 slots
        loss.remember_events(batch)
    assert len(loss.event_memory) == 30 and loss.event_memory.writer.seen == 60
    fresh = FiRLLoss(actor, critic, event_replay=30, event_replay_writer="reservoir")
    fresh.load_state_dict(loss.state_dict())
    assert fresh.event_memory.writer.seen == 60
    with pytest.raises(ValueError, match="event_replay_writer must be one of"):
        FiRLLoss(actor, critic, event_replay=30, event_replay_writer="lifo")


def test_head_epochs_trains_the_head_in_the_first_epochs_only():
    from firl_torchrl.objectives import EventReplayHook, HeadEpochsHook
    from firl_torchrl.objectives.hooks import batch_hooks, run_batch_hooks

    actor, _, _ = _modules()
    critic = make_risk_premium_critic(
        in_features=3, num_actions=2, num_cells=(8,), event_net="separate"
    )
    loss = FiRLLoss(actor, critic, alpha=0.1, head_epochs=2, event_replay=30)
    loss.make_value_estimator(gamma=0.9, lmbda=0.8)
    hooks = batch_hooks(loss)
    assert [type(h) for h in hooks] == [HeadEpochsHook, EventReplayHook]
    batch = _batch(fall_at=(1, 3))
    with torch.no_grad():
        actor(batch)
        loss.value_estimator(batch)
    head_params = loss.critic_network_params["head_net"]
    value_params = loss.critic_network_params["value_net"]
    for epoch, trains in ((0, True), (1, True), (2, False), (3, False)):
        run_batch_hooks(hooks, batch, epoch)
        assert loss.train_head is trains
        loss.zero_grad(set_to_none=True)
        out = loss(batch)
        head_terms = {"loss_premium", "loss_event_replay", "event_prob"}
        assert head_terms <= set(out.keys()) if trains else not head_terms & set(out.keys())
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        head_grad = [p.grad for p in head_params.values(True, True)]
        # the head gets a gradient only while it trains; V and the actor always do
        assert all(g is not None for g in head_grad) is trains
        assert not trains or any(g.abs().sum() > 0 for g in head_grad)
        assert all(p.grad is not None for p in value_params.values(True, True))
    # the estimator still reads kappa from the (frozen) head in the later epochs
    with torch.no_grad():
        loss.value_estimator(batch)
    assert (batch["premium", "kappa"] < 0).any()
    assert batch_hooks(FiRLLoss(actor, critic)) == ()
    for bad in (0, -1, 1.5, True, "1"):
        with pytest.raises(ValueError, match="head_epochs must be None"):
            FiRLLoss(actor, critic, head_epochs=bad)


def test_firl_recipe_with_head_epochs_averages_the_head_terms_over_its_own_minibatches(tmp_path):
    from firl_torchrl.recipes import compose, train

    tiny = [
        "task.num_envs=8",
        "collector.frames_per_batch=64",
        "ppo.mini_batch_size=32",
        "ppo.epochs=4",
        "hidden=[16,16]",
        "progress=false",
        "max_iterations=2",
    ]
    res = train(compose(["method=firl", f"run_dir={tmp_path}", *tiny, "method.loss.head_epochs=1"]))
    row = res.history[-1]
    # loss_premium is logged as the mean over the epoch-0 minibatches, not diluted by the
    # three epochs without it: the first iteration's epoch 0 is a one-epoch run's only epoch
    ref = train(compose(["method=firl", f"run_dir={tmp_path}/ref", *tiny, "ppo.epochs=1"]))
    assert row["train/loss_premium"] > 0 and row["train/event_prob"] > 0
    for key in ("train/loss_premium", "train/event_prob"):
        assert res.history[0][key] == pytest.approx(ref.history[0][key], rel=1e-6)
    assert res.history[0]["train/loss_critic"] != pytest.approx(ref.history[0]["train/loss_critic"])


def test_head_lr_scale_gives_the_event_head_its_own_adam_group_and_anneal_keeps_it(tmp_path):
    from firl_torchrl.recipes import RecipeError, compose, graph, train
    from firl_torchrl.recipes.checkpoint import load_checkpoint
    from firl_torchrl.recipes.train import build_modules

    tiny = [
        "task.num_envs=8",
        "collector.frames_per_batch=64",
        "ppo.mini_batch_size=32",
        "hidden=[16,16]",
        "progress=false",
    ]
    cfg = compose(["method=firl", *tiny, "optim.head_lr_scale=4"])
    _, _, loss, _ = build_modules(cfg, 0)
    optim = graph.make_optimizer(cfg, loss)
    head_ids = {id(p) for p in loss.critic_network.head_net.parameters()}  # (not the RFF buffer)
    rest, head = optim.param_groups
    assert {id(p) for p in head["params"]} == head_ids and not head_ids & {
        id(p) for p in rest["params"]
    }
    assert (rest["lr"], head["lr"]) == (pytest.approx(3e-4), pytest.approx(1.2e-3))
    # annealed, the head keeps 4x the rest's rate (the checkpoint holds the optimiser's groups)
    run = ["method=firl", f"run_dir={tmp_path}", *tiny, "max_iterations=3"]
    train(
        compose(
            [*run, "optim.head_lr_scale=4", "optim.anneal_lr=true", "collector.total_frames=192"]
        )
    )
    rest, head = load_checkpoint(tmp_path)["optim"]["param_groups"]
    assert rest["lr"] < 3e-4 and head["lr"] == pytest.approx(4 * rest["lr"])
    # the default is one group; a method without an event head is told the override is not its
    _, _, plain, _ = build_modules(compose(["method=firl", *tiny]), 0)
    assert len(graph.make_optimizer(compose(["method=firl", *tiny]), plain).param_groups) == 1
    ppo_cfg = compose(["method=ppo", *tiny, "optim.head_lr_scale=2"])
    with pytest.raises(RecipeError, match="no event head"):
        graph.make_optimizer(ppo_cfg, build_modules(ppo_cfg, 0)[2])
    for bad in (0, -1.0, "fast"):
        with pytest.raises(RecipeError, match="head_lr_scale"):
            graph.make_optimizer(
                compose(["method=firl", *tiny, f"optim.head_lr_scale={bad}"]), loss
            )
