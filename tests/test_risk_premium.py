"""The risk premium kappa = CVaR_alpha[y | x, a] - E[y | x, a]: closed form and exact identity.

* :func:`two_point_kappa` against the library's :func:`firl_torchrl.risk.cvar` on the same
  two-point law (weights) and on equal-mass samples of it, every case of ``p`` vs ``alpha``
  and ties;
* the identity: policy iteration on ``r + kappa`` (exact kappa from the model, recomputed with
  V) reaches :meth:`TabularMDP.solve`'s nested optimum on T1, T2 and the contour lattice.
"""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from firl_torchrl.exact import corridor, three_state_example
from firl_torchrl.exact.directional_lattice import directional_lattice
from firl_torchrl.exact.premium import (
    premium_policy_evaluation,
    premium_policy_iteration,
    tabular_kappa,
)
from firl_torchrl.risk import cvar
from firl_torchrl.risk.premium import two_point_cvar, two_point_kappa

f64 = torch.float64
finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
alphas = st.floats(1e-3, 1.0, exclude_min=False)


@settings(max_examples=300, deadline=None)
@given(p=st.floats(0.0, 1.0), y_event=finite, y_other=finite, alpha=alphas)
def test_two_point_kappa_equals_cvar_of_the_weighted_law(p, y_event, y_other, alpha):
    pt = torch.tensor(p, dtype=f64)
    ye, yo = torch.tensor(y_event, dtype=f64), torch.tensor(y_other, dtype=f64)
    values = torch.stack((ye, yo))
    weights = torch.stack((pt, 1 - pt))
    exact = cvar(values, alpha, tail="lower", weights=weights) - (weights * values).sum()
    k = two_point_kappa(pt, ye, yo, alpha)
    scale = 1.0 + abs(y_event) + abs(y_other)
    assert float(k) == pytest.approx(float(exact), abs=1e-9 * scale)
    assert float(k) <= 0.0
    c = two_point_cvar(pt, ye, yo, alpha)
    assert float(c) == pytest.approx(
        float(cvar(values, alpha, "lower", weights=weights)), abs=1e-9 * scale
    )


@settings(max_examples=200, deadline=None)
@given(
    n_event=st.integers(0, 40),
    n=st.integers(1, 40),
    y_event=finite,
    y_other=finite,
    alpha=alphas,
)
def test_two_point_kappa_equals_cvar_of_equal_mass_samples(n_event, n, y_event, y_other, alpha):
    """The same law as samples: ``n_event`` copies of y_event among ``n_event + n``."""
    total = n_event + n
    samples = torch.tensor([y_event] * n_event + [y_other] * n, dtype=f64)
    exact = cvar(samples, alpha, tail="lower") - samples.mean()
    p = torch.tensor(n_event / total, dtype=f64)
    k = two_point_kappa(
        p, torch.tensor(y_event, dtype=f64), torch.tensor(y_other, dtype=f64), alpha
    )
    scale = 1.0 + abs(y_event) + abs(y_other)
    assert float(k) == pytest.approx(float(exact), abs=1e-9 * scale)


@pytest.mark.parametrize(
    ("p", "alpha", "expected"),
    [
        (0.05, 0.1, -(1 / 0.1 - 1) * 0.05 * 10),  # p < alpha: whole event atom in the tail
        (0.1, 0.1, -0.9 * 10),  # p = alpha: both branches agree
        (0.3, 0.1, -0.7 * 10),  # p > alpha: the tail lies in the event atom, CVaR = y_event
        (0.0, 0.1, 0.0),  # point masses: no premium
        (1.0, 0.1, 0.0),
        (0.5, 1.0, 0.0),  # alpha = 1: the mean
    ],
)
def test_two_point_kappa_cases(p, alpha, expected):
    k = two_point_kappa(
        torch.tensor(p, dtype=f64),
        torch.tensor(0.0, dtype=f64),
        torch.tensor(10.0, dtype=f64),
        alpha,
    )
    assert float(k) == pytest.approx(expected, abs=1e-12)


def test_two_point_kappa_is_symmetric_in_which_atom_is_the_event_and_zero_at_ties():
    p = torch.linspace(0, 1, 11, dtype=f64)
    a, b = torch.tensor(-3.0, dtype=f64), torch.tensor(5.0, dtype=f64)
    assert torch.allclose(two_point_kappa(p, a, b, 0.2), two_point_kappa(1 - p, b, a, 0.2))
    assert torch.equal(two_point_kappa(p, b, b, 0.2), torch.zeros_like(p))


@pytest.mark.parametrize("alpha", [0.0, -0.1, 1.5, float("nan")])
def test_two_point_kappa_rejects_a_bad_alpha(alpha):
    with pytest.raises(ValueError, match="alpha"):
        two_point_kappa(torch.tensor(0.1), torch.tensor(0.0), torch.tensor(1.0), alpha)


def test_two_point_kappa_rejects_a_probability_outside_0_1():
    with pytest.raises(ValueError, match="p must lie in"):
        two_point_kappa(torch.tensor(1.5), torch.tensor(0.0), torch.tensor(1.0), 0.1)


# ----------------------------------------------------------------------------- tabular


def test_tabular_kappa_is_zero_on_deterministic_pairs_and_matches_the_two_point_law():
    mdp = corridor()
    V = torch.linspace(0.0, 5.0, mdp.num_states, dtype=f64)
    k = tabular_kappa(mdp, V, 0.99, 0.1)
    det = mdp.probs.max(-1).values > 1 - 1e-12
    assert torch.equal(
        k[det & ~mdp.terminal[:, None]], torch.zeros_like(k[det & ~mdp.terminal[:, None]])
    )
    # a corridor cell: fall (reward 1, terminal) w.p. 0.01, else 1 + 0.99 V(next)
    y_cont = 1.0 + 0.99 * V[3]
    expect = two_point_kappa(
        torch.tensor(0.01, dtype=f64), torch.tensor(1.0, dtype=f64), y_cont, 0.1
    )
    assert float(k[2, 0]) == pytest.approx(float(expect), abs=1e-12)


def _lattice():
    mdp = directional_lattice(cell=0.5, reward="shaped")
    return mdp, mdp.info["gamma"]


@pytest.mark.parametrize("alpha", [0.1, 1.0])
@pytest.mark.parametrize("name", ["T1", "T2", "lattice"])
def test_identity_policy_iteration_on_r_plus_kappa_is_the_nested_optimum(name, alpha):
    """Identity: PI on r~ = r + kappa(V) reaches value iteration's nested optimum."""
    if name == "T1":
        mdp, gamma = three_state_example(), 0.99
    elif name == "T2":
        mdp, gamma = corridor(), 0.99
    else:
        mdp, gamma = _lattice()
    exact = mdp.solve(gamma, alpha, tol=1e-12, max_iters=100_000)
    pi, V = premium_policy_iteration(mdp, gamma, alpha)
    live = ~mdp.terminal
    assert (V - (-exact.value))[live].abs().max() < 1e-8
    assert mdp.most_likely_path(pi) == mdp.most_likely_path(exact.policy)
    # the PI policy's own nested value (the library's evaluation) is the optimum
    ev = mdp.evaluate(pi, gamma, episodes=16, alpha=alpha)
    assert ev["nested_value"] == pytest.approx(float((mdp.start * -exact.value).sum()), abs=1e-8)


def test_premium_evaluation_of_a_stochastic_policy_is_its_nested_value():
    """Mean over the policy's own action, CVaR over the transition: the policy's noise is
    not risk (the nested operator restricted to pi, iterated to its fixed point)."""
    mdp, gamma = corridor(hazard=0.05), 0.99
    pi = torch.full((mdp.num_states, 2), 0.5, dtype=f64)
    V = premium_policy_evaluation(mdp, pi, gamma, 0.1)
    W = torch.zeros(mdp.num_states, dtype=f64)
    from firl_torchrl.exact.premium import tabular_one_step

    for _ in range(5000):
        y = tabular_one_step(mdp, W, gamma)
        cv = cvar(y, 0.1, tail="lower", dim=-1, weights=mdp.probs)
        W = torch.where(mdp.terminal, 0.0, (pi * cv).sum(-1))
    assert (V - W).abs().max() < 1e-9


def test_two_point_kappa_check_false_skips_the_host_read_of_p():
    """``check=False`` (what the estimator passes for ``sigmoid(logit)``) skips the range check,
    which reads ``p`` on the host; the type check stays."""
    p = torch.tensor([1.5], dtype=f64)
    y0, y1 = torch.zeros(1, dtype=f64), torch.ones(1, dtype=f64)
    with pytest.raises(ValueError, match=r"must lie in \[0, 1\]"):
        two_point_kappa(p, y0, y1, 0.1)
    two_point_kappa(p, y0, y1, 0.1, check=False)  # no read of p
    with pytest.raises(ValueError, match="floating-point tensor"):
        two_point_kappa(torch.tensor([1]), y0, y1, 0.1, check=False)
