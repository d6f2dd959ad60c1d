"""The nested-CVaR critic and actor (issue 9): math, estimator, losses, and trained agents
judged against the exact solver (``TabularMDP.solve`` = ``exact.value_iteration``).

T1 (three-state example) and T2 (corridor) train deep agents with ``FiRLNestedLoss`` and
``NestedCVaR`` through :func:`firl_torchrl.recipes.tabular.train_tabular`; the lattice test
T3 lives in ``tests/test_nested_lattice.py``.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from firl_torchrl.exact import corridor, three_state_example
from firl_torchrl.modules import (
    make_categorical_actor,
    make_nested_cvar_critic,
    make_quantile_critic,
)
from firl_torchrl.objectives import (
    CVaRGAE,
    FiRLNestedLoss,
    NestedCVaR,
    QuantileCriticLoss,
    RiskValueEstimators,
    nested_cvar_advantage,
)
from firl_torchrl.recipes.tabular import greedy_report, train_tabular
from firl_torchrl.risk import cvar, rockafellar_uryasev, tail_quantile_levels
from firl_torchrl.risk.quantile import check_tail_levels

# ------------------------------------------------------------------------------ the math


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-10, 10), min_size=1, max_size=8),
    st.lists(st.floats(0.01, 1.0), min_size=8, max_size=8),
    st.floats(0.02, 1.0),
)
def test_rockafellar_uryasev_at_the_var_is_cvar(values, raw, alpha):
    """E[q + min(Y - q, 0)/alpha] at q = VaR_alpha equals the exact CVaR (closed form)."""
    y = torch.tensor(values, dtype=torch.float64)
    w = torch.tensor(raw[: len(values)], dtype=torch.float64)
    w = w / w.sum()
    order = torch.argsort(y)
    cum = torch.cumsum(w[order], 0)
    var = y[order][int(torch.searchsorted(cum, torch.tensor(alpha, dtype=torch.float64) - 1e-12))]
    g = rockafellar_uryasev(y, var, alpha)
    exact = cvar(y, alpha, tail="lower", weights=w)
    assert torch.allclose((w * g).sum(), exact, atol=1e-9)
    # any other q is a lower bound (CVaR = max_q E[g(Y, q)]), and the upper tail mirrors it
    for q in (var - 1.0, var + 0.5):
        assert (w * rockafellar_uryasev(y, q, alpha)).sum() <= exact + 1e-9
    up = rockafellar_uryasev(-y, -var, alpha, tail="upper")
    assert torch.allclose(up, -g)


def test_one_percent_hazard_shows_at_k16_through_the_ru_head_not_the_atoms():
    """CVaR_0.1 of {0 w.p. 0.01, 10 w.p. 0.99} is 9. Sixteen midpoint atoms of the whole
    distribution see no hazard (10), sixteen tail atoms see it at their resolution (8.75),
    the Rockafellar-Uryasev mean is exact."""
    y = torch.tensor([0.0, 10.0])
    w = torch.tensor([0.01, 0.99])
    assert cvar(y, 0.1, tail="lower", weights=w).item() == pytest.approx(9.0)
    mid = torch.tensor([0.0 if t < 0.01 else 10.0 for t in ((torch.arange(16) + 0.5) / 16)])
    assert cvar(mid, 0.1, tail="lower").item() == pytest.approx(10.0)
    tail = torch.tensor([0.0 if t < 0.01 else 10.0 for t in tail_quantile_levels(16, 0.1)])
    assert tail.mean().item() == pytest.approx(9.375)  # one atom of 16 below 1%
    assert (w * rockafellar_uryasev(y, torch.tensor(10.0), 0.1)).sum().item() == pytest.approx(9.0)


def test_tail_levels():
    taus = tail_quantile_levels(16, 0.1, dtype=torch.float64)
    assert taus[-1].item() == pytest.approx(0.1) and (taus[1:] > taus[:-1]).all()
    assert taus[0].item() == pytest.approx(0.1 / 16)
    assert torch.allclose(tail_quantile_levels(4, 1.0), torch.tensor([0.125, 0.375, 0.625, 0.875]))
    check_tail_levels(taus, 0.1)
    with pytest.raises(ValueError, match=r"do not fit alpha=0.2.*tail_quantile_levels"):
        check_tail_levels(taus, 0.2)


def test_nested_cvar_advantage_closed_form():
    r = torch.tensor([[1.0], [1.0], [0.0]])
    term = torch.tensor([[False], [False], [True]])
    v, q, nv = torch.full((3, 1), 2.0), torch.full((3, 1), 3.0), torch.tensor([[4.0], [1.0], [5.0]])
    y, g, a = nested_cvar_advantage(r, term, v, q, nv, gamma=0.5, alpha=0.25)
    assert y.squeeze(-1).tolist() == [3.0, 1.5, 0.0]
    assert g.squeeze(-1).tolist() == [3.0, 3.0 + (1.5 - 3.0) / 0.25, 3.0 - 3.0 / 0.25]
    assert torch.equal(a, g - v)
    y1, g1, _ = nested_cvar_advantage(r, term, v, q, nv, gamma=0.5, alpha=1.0)
    assert torch.equal(g1, y1)  # alpha = 1: TD(0)
    _, gu, _ = nested_cvar_advantage(-r, term, -v, -q, -nv, gamma=0.5, alpha=0.25, tail="upper")
    assert torch.allclose(gu, -g)


# ------------------------------------------------------------------------------ estimator


def _transitions(B=6, T=4, seed=0, obs=3):
    g = torch.Generator().manual_seed(seed)
    term = torch.zeros(B, T, 1, dtype=torch.bool)
    term[0, -1] = True
    trunc = torch.zeros(B, T, 1, dtype=torch.bool)
    trunc[1, -1] = True
    return TensorDict(
        {
            "observation": torch.randn(B, T, obs, generator=g),
            "next": {
                "observation": torch.randn(B, T, obs, generator=g),
                "reward": torch.randn(B, T, 1, generator=g),
                "done": term | trunc,
                "terminated": term,
            },
        },
        [B, T],
    )


def test_estimator_bootstraps_the_scalar_value_and_scores_each_transition_alone():
    torch.manual_seed(0)
    critic = make_nested_cvar_critic(8, in_features=3, last_layer_gain=1.0)
    est = NestedCVaR(gamma=0.9, value_network=critic, alpha=0.2)
    td = est(_transitions())
    with torch.no_grad():
        here = critic(td.select("observation").clone())
        there = critic(td["next"].select("observation").clone())
    nv = there["state_value"] * (~td["next", "terminated"])  # truncation bootstraps
    y = td["next", "reward"] + 0.9 * nv
    q = here["state_value_quantiles"][..., -1:]
    g = q + (y - q).clamp_max(0) / 0.2
    assert torch.allclose(td["value_target_quantiles"], y)
    assert torch.allclose(td["value_target"], g)
    assert torch.allclose(td["advantage"], g - here["state_value"])
    assert td["value_target_quantiles"].shape == (6, 4, 1)
    flat = est(_transitions().reshape(-1))  # a replay buffer's flat sample: same numbers
    assert torch.allclose(flat["advantage"], td["advantage"].reshape(-1, 1))
    assert not td["advantage"].requires_grad


def test_estimator_reads_values_without_a_network_and_names_missing_keys():
    td = _transitions()
    td["state_value"] = torch.zeros(6, 4, 1)
    td["state_value_quantiles"] = torch.zeros(6, 4, 5)
    td["next", "state_value"] = torch.ones(6, 4, 1)
    out = NestedCVaR(gamma=1.0, value_network=None, alpha=1.0)(td)
    nt = (~td["next", "terminated"]).float()
    assert torch.allclose(out["advantage"], td["next", "reward"] + nt)
    with pytest.raises(KeyError, match="make_nested_cvar_critic"):
        NestedCVaR(gamma=1.0, value_network=None)(_transitions())
    with pytest.raises(KeyError, match="state_value"):  # a return critic has no V_alpha head
        NestedCVaR(gamma=0.9, value_network=make_quantile_critic(4, in_features=3))(_transitions())


def test_losses_default_to_the_nested_estimator_and_keep_the_return_one_explicit():
    actor = make_categorical_actor(2, in_features=3)
    loss = FiRLNestedLoss(actor, make_nested_cvar_critic(4, in_features=3), entropy_coeff=0.01)
    loss.make_value_estimator()
    assert isinstance(loss.value_estimator, NestedCVaR) and loss.value_estimator.alpha == 0.1
    loss.alpha = 0.3
    assert loss.value_estimator.alpha == 0.3
    ret = FiRLNestedLoss(actor, make_quantile_critic(4, in_features=3), critic_target="return")
    ret.make_value_estimator()
    assert isinstance(ret.value_estimator, CVaRGAE)
    with pytest.raises(NotImplementedError):
        ret.make_value_estimator(RiskValueEstimators.NestedCVaR)
    q = QuantileCriticLoss(make_nested_cvar_critic(4, in_features=3))
    q.make_value_estimator("nestedcvar", gamma=0.5)
    assert isinstance(q.value_estimator, NestedCVaR) and float(q.value_estimator.gamma) == 0.5


def test_nested_critic_loss_is_pinball_at_tail_levels_plus_least_squares_on_ru():
    torch.manual_seed(0)
    critic = make_nested_cvar_critic(4, in_features=3, last_layer_gain=1.0)
    loss = QuantileCriticLoss(critic, alpha=0.2, kappa=0.0, reduction="none")
    td = _transitions(B=5, T=1).reshape(-1)
    loss.make_value_estimator(gamma=0.9)
    out = loss(td.clone())
    est = loss.value_estimator(td.clone())
    with torch.no_grad():
        pred = critic(td.select("observation").clone())
    taus = tail_quantile_levels(4, 0.2)
    u = est["value_target_quantiles"] - pred["state_value_quantiles"]
    pinball = ((taus - (u < 0).float()).abs() * u.abs()).sum(-1)
    ls = 0.5 * (pred["state_value"] - est["value_target"]).squeeze(-1) ** 2
    assert torch.allclose(out["loss_critic"], pinball + ls, atol=1e-6)
    assert torch.allclose(out["cvar_value"], pred["state_value"].mean())


def test_bad_input_names_the_parameter_and_the_fix():
    actor = make_categorical_actor(2, in_features=3)
    critic = make_nested_cvar_critic(4, in_features=3)
    for alpha in (0.0, 1.5, -0.1, float("nan")):
        with pytest.raises(ValueError, match=r"alpha must lie in \(0, 1\]"):
            FiRLNestedLoss(actor, critic, alpha=alpha)
        with pytest.raises(ValueError, match="alpha"):
            NestedCVaR(gamma=0.9, value_network=critic, alpha=alpha)
        with pytest.raises(ValueError, match="alpha"):
            tail_quantile_levels(4, alpha)
    for k in (0, -3):
        with pytest.raises(ValueError, match=r"num_quantiles must be a positive int.*K >= 1"):
            make_nested_cvar_critic(k)
        with pytest.raises(ValueError, match="num_quantiles must be >= 1"):
            tail_quantile_levels(k, 0.1)
    with pytest.raises(
        ValueError, match=r"do not fit alpha=0.1.*tail_quantile_levels\(K, alpha=0.1\)"
    ):
        FiRLNestedLoss(actor, critic, alpha=0.1, quantile_levels=tail_quantile_levels(4, 0.25))
    fitted = FiRLNestedLoss(actor, critic, alpha=0.1, quantile_levels=tail_quantile_levels(4, 0.1))
    with pytest.raises(ValueError, match="do not fit alpha=0.5"):
        fitted.alpha = 0.5  # the explicit levels were made for 0.1
    with pytest.raises(ValueError, match="quantile_levels applies to critic_target='nested'"):
        FiRLNestedLoss(
            actor, critic, critic_target="return", quantile_levels=tail_quantile_levels(4, 0.1)
        )
    with pytest.raises(ValueError, match=r"critic_target must be 'nested'.*or 'return'.*'td0'"):
        FiRLNestedLoss(actor, critic, critic_target="td0")
    with pytest.raises(ValueError, match=r"critic_target must be"):
        QuantileCriticLoss(critic, critic_target="nestd")
    with pytest.raises(ValueError, match=r"target must be 'td0' or 'lambda_shift'"):
        CVaRGAE(gamma=0.9, lmbda=0.5, value_network=None, target="nested")
    loss = FiRLNestedLoss(actor, critic, quantile_levels=tail_quantile_levels(3, 0.1))
    with pytest.raises(ValueError, match="3 levels but the critic writes 4 atoms"):
        td = _transitions(B=2, T=1).reshape(-1)
        with torch.no_grad():
            actor(td)
        loss(td)


# ------------------------------------------------------------------------------ T1, T2


def test_t1_three_state_example_safe_at_alpha_01_risky_at_alpha_1():
    """T1. At s0, risky slips with 5% (return 0) else reaches +10; safe reaches +8. Exact
    (gamma 0.99): mean 9.49 vs 7.99, nested CVaR_0.1 4.99 vs 7.99. Deep agents, 3 of 3 seeds.

    On the return-distribution estimator (``critic_target="return"``, CVaRGAE, lambda 0 or
    0.95, same budget) every seed picks *risky* at alpha 0.1 (P(risky) = 1.000, measured
    2026-12-16): the actor averages over the decision's own slip.
    Measured with NestedCVaR: P(safe) 1.000 (alpha 0.1), P(risky) 1.000 (alpha 1), seeds 0-2;
    V_alpha(s0) 7.97-7.99 (exact 7.99) and 9.53-9.63 (exact 9.49). About 3 s per run.
    """
    mdp = three_state_example()
    exact = {a: (-mdp.solve(0.99, a, tol=1e-10).q_values[0]).tolist() for a in (0.1, 1.0)}
    assert exact[0.1] == pytest.approx([4.99, 7.99], abs=1e-3)  # [risky, safe]
    assert exact[1.0] == pytest.approx([9.49, 7.99], abs=1e-3)
    for seed in range(3):
        averse = greedy_report(train_tabular(mdp, alpha=0.1, seed=seed, iterations=40), mdp)
        neutral = greedy_report(train_tabular(mdp, alpha=1.0, seed=seed, iterations=40), mdp)
        assert averse["probs"][0, 1] > 0.9, (seed, averse["probs"][0])
        assert neutral["probs"][0, 0] > 0.9, (seed, neutral["probs"][0])
        assert averse["value"][0].item() == pytest.approx(7.99, rel=0.05)


def test_t2_corridor_value_within_10_percent_and_side_path_chosen():
    """T2. Ten corridor steps at 1% fall each against a safe side path worth 0.5 less.
    Exact (gamma 0.99): V_0.1(entry) 6.281 (9.562 without the hazard, 9.150 mean); at the fork
    corridor 7.218 vs side 9.966 at alpha 0.1. K = 16 tail atoms, kappa 0 (pinball: the
    Huber loss's minimiser sits ~0.09 below the VaR of a 99% point mass, which the RU target
    multiplies). Half the episodes start at the entry so that the corridor stays visited
    while the actor leaves it. Measured (seeds 0-2): V_alpha(entry) 6.06 / 6.11 / 6.12,
    P(side) >= 0.997.
    """
    mdp = corridor()
    exact = -mdp.solve(0.99, 0.1, tol=1e-10).value[1].item()
    assert exact == pytest.approx(6.2813, abs=1e-3)
    start = torch.zeros_like(mdp.start)
    start[0] = start[1] = 0.5
    explore = dataclasses.replace(mdp, start=start)
    for seed in range(3):
        run = train_tabular(
            explore, alpha=0.1, seed=seed, iterations=60, num_envs=512, lr=3e-3, kappa=0.0
        )
        rep = greedy_report(run, mdp)
        assert rep["value"][1].item() == pytest.approx(exact, rel=0.10), seed
        assert rep["probs"][0, 1] > 0.9, (seed, rep["probs"][0])


# ------------------------------------------------------------------------------ action-conditioned


def test_action_conditioned_critic_reads_the_action_and_clips_the_var_at_its_mean():
    torch.manual_seed(0)
    critic = make_nested_cvar_critic(4, in_features=3, num_actions=2, last_layer_gain=1.0)
    td = _transitions(B=3, T=2)
    td["action"] = torch.randint(0, 2, (3, 2))
    out = critic(td.clone())
    assert out["state_value_quantiles"].shape == (3, 2, 4)
    assert out["state_action_mean"].shape == out["state_value"].shape == (3, 2, 1)
    nxt = critic(td["next"].clone())  # no action at the next state: V only
    assert "state_value" in nxt.keys() and "state_value_quantiles" not in nxt.keys()
    one_hot = td.clone()
    one_hot["action"] = torch.nn.functional.one_hot(td["action"], 2).float()
    assert torch.allclose(critic(one_hot)["state_value_quantiles"], out["state_value_quantiles"])
    est = NestedCVaR(gamma=0.9, value_network=critic, alpha=0.25)(td.clone())
    var = torch.minimum(out["state_value_quantiles"][..., -1:], out["state_action_mean"])
    y = est["value_target_quantiles"]
    assert torch.allclose(est["value_target"], var + (y - var).clamp_max(0) / 0.25)
    # the critic loss adds least squares of the mean onto y
    loss = QuantileCriticLoss(critic, alpha=0.25, kappa=0.0, reduction="none")
    plain = QuantileCriticLoss(
        make_nested_cvar_critic(4, in_features=3), alpha=0.25, kappa=0.0, reduction="none"
    )
    flat = est.reshape(-1)
    with torch.no_grad():
        lq = loss(flat.clone())["loss_critic"]
        pred = critic(flat.clone())
    taus = tail_quantile_levels(4, 0.25)
    u = flat["value_target_quantiles"] - pred["state_value_quantiles"]
    expected = ((taus - (u < 0).float()).abs() * u.abs()).sum(-1)
    expected += 0.5 * (pred["state_value"] - flat["value_target"]).squeeze(-1) ** 2
    expected += 0.5 * (pred["state_action_mean"] - flat["value_target_quantiles"]).squeeze(-1) ** 2
    assert torch.allclose(lq, expected, atol=1e-5)
    assert plain.critic_target == "nested"
    with pytest.raises(ValueError, match="not both"):
        make_nested_cvar_critic(4, num_actions=2, action_dim=2)
    with pytest.raises(ValueError, match="action_dim must be a positive int"):
        make_nested_cvar_critic(4, action_dim=0)


def test_t1_with_the_action_conditioned_critic():
    """T1 with :class:`NestedCVaRQCritic` (the VaR atom of ``y | x, a``). Measured: P(safe)
    0.998-1.000 at alpha 0.1, P(risky) 1.000 at alpha 1, seeds 0-2."""
    mdp = three_state_example()
    for seed in range(3):
        kw = dict(seed=seed, iterations=40, action_conditioned=True)
        averse = greedy_report(train_tabular(mdp, alpha=0.1, **kw), mdp)
        neutral = greedy_report(train_tabular(mdp, alpha=1.0, **kw), mdp)
        assert averse["probs"][0, 1] > 0.9, (seed, averse["probs"][0])
        assert neutral["probs"][0, 0] > 0.9, (seed, neutral["probs"][0])
