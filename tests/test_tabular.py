"""The exact tabular theory: nested-CVaR Bellman operator and value iteration."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from firl_torchrl.exact import CVaRBellmanOperator, ValueIterationResult, value_iteration

SETTINGS = settings(max_examples=50, deadline=None)


def _random_mdp(seed: int, S: int = 6, A: int = 3, B: int = 4):
    """A random sparse MDP: B successors per pair, Dirichlet-like probabilities, costs in [0, 1]."""
    g = torch.Generator().manual_seed(seed)
    next_states = torch.randint(0, S, (S, A, B), generator=g)
    probs = torch.rand(S, A, B, generator=g, dtype=torch.float64) + 1e-3
    probs = probs / probs.sum(-1, keepdim=True)
    cost = torch.rand(S, A, generator=g, dtype=torch.float64)
    return next_states, probs, cost


def _dense(next_states: torch.Tensor, probs: torch.Tensor) -> torch.Tensor:
    S, A, _ = next_states.shape
    P = torch.zeros(S, A, S, dtype=probs.dtype)
    return P.scatter_add_(-1, next_states, probs)


def _catastrophe_mdp():
    """State 0 chooses: safe (cost 1, to the goal) or risky (cost 0, 5% to a cost-10 state)."""
    P = torch.zeros(3, 2, 3, dtype=torch.float64)
    P[0, 0, 2] = 1.0
    P[0, 1, 2], P[0, 1, 1] = 0.95, 0.05
    P[1, :, 2] = 1.0
    P[2, :, 2] = 1.0
    c = torch.tensor([[1.0, 0.0], [10.0, 10.0], [0.0, 0.0]], dtype=torch.float64)
    return P, c


MDP = st.tuples(
    st.integers(0, 2**31 - 1),  # seed
    st.integers(1, 10),  # S
    st.integers(1, 4),  # A
    st.integers(1, 5),  # B
)


@SETTINGS
@given(
    mdp=MDP,
    gamma=st.floats(0.0, 0.99),
    alpha=st.floats(0.01, 1.0),
    scale=st.sampled_from([1e-3, 1.0, 100.0]),
)
def test_contraction_in_sup_norm(mdp, gamma, alpha, scale):
    seed, S, A, B = mdp
    ns, pr, c = _random_mdp(seed, S, A, B)
    op = CVaRBellmanOperator((ns, pr), c, gamma, alpha)
    g = torch.Generator().manual_seed(seed + 1)
    V1 = scale * torch.randn(S, generator=g, dtype=torch.float64)
    V2 = V1 + scale * torch.randn(S, generator=g, dtype=torch.float64)
    lhs = (op(V1) - op(V2)).abs().max()
    rhs = gamma * (V1 - V2).abs().max()
    assert lhs <= rhs + 1e-12 * (1 + scale)
    policy = torch.randint(0, A, (S,), generator=g)
    lhs_pi = (op.policy_backup(V1, policy) - op.policy_backup(V2, policy)).abs().max()
    assert lhs_pi <= rhs + 1e-12 * (1 + scale)


@SETTINGS
@given(mdp=MDP, gamma=st.floats(0.0, 0.99), alpha=st.floats(0.01, 1.0))
def test_monotone_and_translation_equivariant(mdp, gamma, alpha):
    seed, S, A, B = mdp
    ns, pr, c = _random_mdp(seed, S, A, B)
    op = CVaRBellmanOperator((ns, pr), c, gamma, alpha)
    g = torch.Generator().manual_seed(seed + 2)
    V1 = torch.randn(S, generator=g, dtype=torch.float64)
    V2 = V1 + torch.rand(S, generator=g, dtype=torch.float64)  # V2 >= V1
    assert (op(V1) <= op(V2) + 1e-12).all()
    torch.testing.assert_close(op(V1 + 3.0), op(V1) + gamma * 3.0, rtol=0, atol=1e-12)


@SETTINGS
@given(mdp=MDP, gamma=st.floats(0.0, 0.99), alpha=st.floats(0.01, 1.0))
def test_greedy_policy_attains_the_min(mdp, gamma, alpha):
    seed, S, A, B = mdp
    ns, pr, c = _random_mdp(seed, S, A, B)
    op = CVaRBellmanOperator((ns, pr), c, gamma, alpha)
    V = torch.randn(S, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    TV, policy = op.backup(V)
    torch.testing.assert_close(op.policy_backup(V, policy), TV, rtol=0, atol=1e-12)
    torch.testing.assert_close(op.q_values(V).min(-1).values, TV, rtol=0, atol=0)
    for a in range(A):
        pi = torch.full((S,), a, dtype=torch.long)
        assert (op.policy_backup(V, pi) >= TV - 1e-12).all()


@pytest.mark.parametrize("alpha", [0.05, 0.3, 1.0])
@pytest.mark.parametrize("seed", [0, 1])
def test_fixed_point_is_the_same_from_different_starts(seed, alpha):
    gamma, tol = 0.9, 1e-9
    ns, pr, c = _random_mdp(seed, S=20, A=4, B=5)
    op = CVaRBellmanOperator((ns, pr), c, gamma, alpha)
    g = torch.Generator().manual_seed(seed)
    starts = [
        None,
        100.0 * torch.rand(20, generator=g, dtype=torch.float64),
        -50.0 * torch.rand(20, generator=g, dtype=torch.float64),
    ]
    results = [
        value_iteration(op, V0, tol=tol, eval_steps=m, extrapolate=x)
        for V0 in starts
        for m in (0, 5)
        for x in (False, True)
    ]
    bound = 2 * gamma * tol / (1 - gamma)  # each result lies within gamma*tol/(1-gamma) of V*
    for res in results:
        assert isinstance(res, ValueIterationResult)
        assert res.converged and res.residuals[-1] <= tol
        assert res.iterations == len(res.residuals)
        torch.testing.assert_close(res.value, results[0].value, rtol=0, atol=bound)
        torch.testing.assert_close(op(res.value), res.value, rtol=0, atol=tol)
        # the policies agree wherever the action gap is well above the value error
        q = results[0].q_values.sort(-1).values
        clear = (q[:, 1] - q[:, 0] > 1e-6) if q.shape[1] > 1 else torch.ones(20, dtype=bool)
        assert torch.equal(res.policy[clear], results[0].policy[clear])


def test_plain_value_iteration_residuals_contract():
    gamma = 0.8
    ns, pr, c = _random_mdp(3, S=15, A=3, B=4)
    res = value_iteration(((ns, pr), c, gamma, 0.2), tol=1e-10, eval_steps=0, extrapolate=False)
    r = res.residuals
    assert res.converged and res.sweeps == res.iterations
    assert (r[1:] <= gamma * r[:-1] + 1e-14).all()


@settings(max_examples=25, deadline=None)
@given(mdp=MDP, gamma=st.floats(0.1, 0.9), alpha=st.floats(0.01, 1.0))
def test_macqueen_bounds_enclose_the_fixed_point(mdp, gamma, alpha):
    """TV + g/(1-g) min(TV - V) <= V* <= TV + g/(1-g) max(TV - V) for any V: the
    inequality that justifies value_iteration's extrapolation."""
    seed, S, A, B = mdp
    ns, pr, c = _random_mdp(seed, S, A, B)
    op = CVaRBellmanOperator((ns, pr), c, gamma, alpha)
    v_star = value_iteration(op, tol=1e-12, eval_steps=0, extrapolate=False).value
    V = 3.0 * torch.randn(S, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    TV = op(V)
    r = TV - V
    k = gamma / (1 - gamma)
    slack = 1e-10 * (1 + r.abs().max())
    assert (TV + k * r.min() <= v_star + slack).all()
    assert (v_star <= TV + k * r.max() + slack).all()


def test_extrapolation_needs_fewer_backups():
    ns, pr, c = _random_mdp(5, S=200, A=4, B=6)
    op = CVaRBellmanOperator((ns, pr), c, 0.95, 0.3)
    plain = value_iteration(op, eval_steps=0, extrapolate=False)
    fast = value_iteration(op)
    assert plain.converged and fast.converged
    assert fast.sweeps < plain.sweeps / 2
    torch.testing.assert_close(fast.value, plain.value, rtol=0, atol=2 * 0.95e-6 / 0.05)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_alpha_one_is_the_expected_value_operator(seed):
    gamma = 0.9
    ns, pr, c = _random_mdp(seed, S=12, A=3, B=4)
    P = _dense(ns, pr)
    op = CVaRBellmanOperator(P, c, gamma, alpha=1.0)
    V = torch.randn(12, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    expected_q = c + gamma * torch.einsum("sat,t->sa", P, V)
    torch.testing.assert_close(op.q_values(V), expected_q, rtol=0, atol=1e-12)
    # the fixed point solves the linear Bellman equation of its policy, which is optimal
    res = value_iteration(op, tol=1e-12)
    rows = torch.arange(12)
    P_pi, c_pi = P[rows, res.policy], c[rows, res.policy]
    V_pi = torch.linalg.solve(torch.eye(12, dtype=torch.float64) - gamma * P_pi, c_pi)
    torch.testing.assert_close(res.value, V_pi, rtol=0, atol=1e-9)
    q_pi = c + gamma * torch.einsum("sat,t->sa", P, V_pi)
    assert (q_pi >= V_pi[:, None] - 1e-9).all()  # no one-step improvement


@pytest.mark.parametrize("alpha", [0.02, 0.1, 0.5, 1.0])
def test_alpha_below_one_is_not_the_mean(alpha):
    """CVaR_alpha >= mean: the risk-averse backup dominates the expected-value one."""
    ns, pr, c = _random_mdp(7, S=10, A=2, B=5)
    V = torch.randn(10, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    risky = CVaRBellmanOperator((ns, pr), c, 0.9, alpha).q_values(V)
    neutral = CVaRBellmanOperator((ns, pr), c, 0.9, 1.0).q_values(V)
    assert (risky >= neutral - 1e-12).all()
    if alpha < 0.5:
        assert (risky > neutral + 1e-6).any()


@pytest.mark.parametrize("alpha", [0.05, 0.25, 1.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dense_and_sparse_forms_agree(seed, alpha):
    ns, pr, c = _random_mdp(seed, S=9, A=3, B=4)  # repeated successors happen here
    dense = CVaRBellmanOperator(_dense(ns, pr), c, 0.9, alpha)
    sparse = CVaRBellmanOperator((ns, pr), c, 0.9, alpha)
    assert dense.num_successors <= 9
    V = torch.randn(9, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    torch.testing.assert_close(dense.q_values(V), sparse.q_values(V), rtol=0, atol=1e-12)
    rd, rs = value_iteration(dense, tol=1e-10), value_iteration(sparse, tol=1e-10)
    torch.testing.assert_close(rd.value, rs.value, rtol=0, atol=1e-9)
    assert torch.equal(rd.policy, rs.policy)


def test_dense_form_keeps_every_nonzero():
    P, c = _catastrophe_mdp()
    op = CVaRBellmanOperator(P, c, 0.9, 0.1)
    assert op.num_successors == 2
    torch.testing.assert_close(_dense(op.next_states, op.probs), P, rtol=0, atol=0)


@pytest.mark.parametrize(
    "alpha, safe",
    [(0.01, True), (0.05, True), (0.1, True), (0.3, True), (0.6, False), (1.0, False)],
)
def test_rare_catastrophe_risk_averse_vs_risk_neutral(alpha, safe):
    """Closed form: CVaR_alpha of {10 w.p. 0.05, 0 w.p. 0.95} is 10 for alpha <= 0.05, else
    0.5/alpha. The risky action's value is 0.9 * that (mean 0.45 < 1), the safe one's is 1."""
    P, c = _catastrophe_mdp()
    res = value_iteration((P, c, 0.9, alpha), tol=1e-12)
    risky = 0.9 * (10.0 if alpha <= 0.05 else 0.5 / alpha)
    assert res.policy[0].item() == (0 if safe else 1)
    expected = torch.tensor([min(1.0, risky), 10.0, 0.0], dtype=torch.float64)
    torch.testing.assert_close(res.value, expected, rtol=0, atol=1e-9)
    torch.testing.assert_close(
        res.q_values[0], torch.tensor([1.0, risky], dtype=torch.float64), rtol=0, atol=1e-9
    )


def test_float32_inputs_compute_in_float64():
    ns, pr, c = _random_mdp(0)
    op = CVaRBellmanOperator((ns, pr.float()), c.float(), 0.9, 0.5)
    assert op.probs.dtype == op.cost.dtype == torch.float64
    assert op(torch.zeros(6)).dtype == torch.float64


def test_not_converging_warns():
    ns, pr, c = _random_mdp(0)
    with pytest.warns(RuntimeWarning, match="max_iters"):
        res = value_iteration(((ns, pr), c, 0.99, 0.5), max_iters=2)
    assert not res.converged and res.iterations == 2


def _bad_inputs():
    ns, pr, c = _random_mdp(0, S=4, A=2, B=3)
    P = _dense(ns, pr)
    neg = pr.clone()
    neg[0, 0, 0] = -0.1
    neg[0, 0, 1] += 0.1
    return [
        ("gamma", dict(P=(ns, pr), c=c, gamma=1.0, alpha=0.5)),
        ("gamma", dict(P=(ns, pr), c=c, gamma=-0.1, alpha=0.5)),
        ("gamma", dict(P=(ns, pr), c=c, gamma=float("nan"), alpha=0.5)),
        ("alpha", dict(P=(ns, pr), c=c, gamma=0.9, alpha=0.0)),
        ("alpha", dict(P=(ns, pr), c=c, gamma=0.9, alpha=1.5)),
        ("alpha", dict(P=(ns, pr), c=c, gamma=0.9, alpha=float("nan"))),
        ("sum to 1", dict(P=(ns, 2 * pr), c=c, gamma=0.9, alpha=0.5)),
        ("negative", dict(P=(ns, neg), c=c, gamma=0.9, alpha=0.5)),
        ("sum to 1", dict(P=P * 0.5, c=c, gamma=0.9, alpha=0.5)),
        ("dense P", dict(P=P[:, :, :3], c=c, gamma=0.9, alpha=0.5)),
        ("next_states", dict(P=(ns + 4, pr), c=c, gamma=0.9, alpha=0.5)),
        ("next_states", dict(P=(ns.float(), pr), c=c, gamma=0.9, alpha=0.5)),
        ("next_states", dict(P=(ns[:3], pr[:3]), c=c, gamma=0.9, alpha=0.5)),
        ("probs", dict(P=(ns, pr[..., :2]), c=c, gamma=0.9, alpha=0.5)),
        ("c ", dict(P=(ns, pr), c=c[0], gamma=0.9, alpha=0.5)),
        ("c holds", dict(P=(ns, pr), c=c.masked_fill(c > 0.5, float("nan")), gamma=0.9, alpha=0.5)),
        ("P must be", dict(P=[ns], c=c, gamma=0.9, alpha=0.5)),
    ]


@pytest.mark.parametrize("match, kwargs", _bad_inputs())
def test_bad_inputs_raise(match, kwargs):
    with pytest.raises(ValueError, match=match):
        CVaRBellmanOperator(**kwargs)


def test_bad_calls_raise():
    ns, pr, c = _random_mdp(0, S=4, A=2, B=3)
    op = CVaRBellmanOperator((ns, pr), c, 0.9, 0.5)
    with pytest.raises(ValueError, match="V must"):
        op(torch.zeros(5))
    with pytest.raises(ValueError, match="policy"):
        op.policy_backup(torch.zeros(4), torch.zeros(3, dtype=torch.long))
    with pytest.raises(ValueError, match="tol"):
        value_iteration(op, tol=0.0)
    with pytest.raises(ValueError, match="eval_steps"):
        value_iteration(op, eval_steps=-1)
    with pytest.raises(ValueError, match="max_iters"):
        value_iteration(op, max_iters=0)
    with pytest.raises(ValueError, match="extrapolate"):
        value_iteration(op, extrapolate=1)
    with pytest.raises(ValueError, match="V0"):
        value_iteration(op, V0=torch.full((4,), float("inf")))
    with pytest.raises(ValueError, match="tuple"):
        value_iteration((ns, pr, c))
