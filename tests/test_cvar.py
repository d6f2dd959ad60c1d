"""firl_torchrl.risk.cvar: closed forms, monotonicity, sorting, alpha checks, sign identity."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from firl_torchrl.risk import check_alpha, cvar

N_MC = 400_000
ALPHAS = (0.01, 0.05, 0.1, 0.25, 0.5, 1.0)


def _mc_tolerance(x: torch.Tensor, alpha: float, tail: str) -> float:
    """6 standard errors of the empirical CVaR (its asymptotic variance is
    Var[(X - VaR)^+] / (alpha^2 n) for the upper tail, mirrored for the lower one)."""
    y = x if tail == "upper" else -x
    var = torch.quantile(y[:100_000], 1 - alpha) if alpha < 1 else y.min()
    excess = (y - var).clamp_min(0)
    se = excess.std().item() / (alpha * math.sqrt(y.numel()))
    return 6 * se + 1e-4


def _normal_cvar(mu, sigma, alpha, tail):
    if alpha == 1.0:
        return mu
    z = torch.distributions.Normal(0.0, 1.0)
    phi = math.exp(-0.5 * z.icdf(torch.tensor(1 - alpha)).item() ** 2) / math.sqrt(2 * math.pi)
    return mu + sigma * phi / alpha if tail == "upper" else mu - sigma * phi / alpha


def _uniform_cvar(a, b, alpha, tail):
    return b - alpha * (b - a) / 2 if tail == "upper" else a + alpha * (b - a) / 2


def _exponential_cvar(rate, alpha, tail):
    if tail == "upper":
        return (1 - math.log(alpha)) / rate
    if alpha == 1.0:
        return 1 / rate
    return (1 + (1 - alpha) * math.log(1 - alpha) / alpha) / rate


@pytest.mark.parametrize("tail", ["upper", "lower"])
@pytest.mark.parametrize("alpha", ALPHAS)
def test_closed_form_normal(alpha, tail):
    gen = torch.Generator().manual_seed(0)
    x = 1.5 + 2.0 * torch.randn(N_MC, generator=gen, dtype=torch.float64)
    got = cvar(x, alpha, tail=tail).item()
    assert got == pytest.approx(
        _normal_cvar(1.5, 2.0, alpha, tail), abs=_mc_tolerance(x, alpha, tail)
    )


@pytest.mark.parametrize("tail", ["upper", "lower"])
@pytest.mark.parametrize("alpha", ALPHAS)
def test_closed_form_uniform(alpha, tail):
    gen = torch.Generator().manual_seed(1)
    x = -1.0 + 4.0 * torch.rand(N_MC, generator=gen, dtype=torch.float64)
    got = cvar(x, alpha, tail=tail).item()
    expected = _uniform_cvar(-1.0, 3.0, alpha, tail)
    assert got == pytest.approx(expected, abs=_mc_tolerance(x, alpha, tail))


@pytest.mark.parametrize("tail", ["upper", "lower"])
@pytest.mark.parametrize("alpha", ALPHAS)
def test_closed_form_exponential(alpha, tail):
    gen = torch.Generator().manual_seed(2)
    u = torch.rand(N_MC, generator=gen, dtype=torch.float64)
    x = -torch.log1p(-u) / 0.5  # rate 0.5
    got = cvar(x, alpha, tail=tail).item()
    expected = _exponential_cvar(0.5, alpha, tail)
    assert got == pytest.approx(expected, abs=_mc_tolerance(x, alpha, tail))


def test_closed_form_of_exact_quantiles():
    """CVaR of a fine midpoint-quantile grid of N(0,1) converges to the closed form
    (the piecewise-constant quantile function, no Monte-Carlo noise)."""
    k = 20_000
    taus = (torch.arange(1, k + 1, dtype=torch.float64) - 0.5) / k
    q = torch.distributions.Normal(0.0, 1.0).icdf(taus)
    for alpha in (0.05, 0.1, 0.3):
        assert cvar(q, alpha).item() == pytest.approx(_normal_cvar(0, 1, alpha, "upper"), abs=2e-3)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-100, 100, allow_nan=False), min_size=1, max_size=30),
    st.floats(1e-3, 1.0),
    st.floats(1e-3, 1.0),
    st.sampled_from(["upper", "lower"]),
)
def test_monotone_in_alpha(xs, a1, a2, tail):
    x = torch.tensor(xs, dtype=torch.float64)
    lo, hi = min(a1, a2), max(a1, a2)
    c_lo, c_hi = cvar(x, lo, tail=tail).item(), cvar(x, hi, tail=tail).item()
    tol = 1e-9 * (1 + x.abs().max().item())
    if tail == "upper":  # a smaller tail is a worse (larger) mean
        assert c_lo >= c_hi - tol
    else:
        assert c_lo <= c_hi + tol
    assert x.min().item() - tol <= c_lo <= x.max().item() + tol


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-100, 100, allow_nan=False), min_size=1, max_size=30),
    st.floats(1e-3, 1.0),
    st.sampled_from(["upper", "lower"]),
    st.integers(0, 2**31 - 1),
)
def test_sorted_equals_unsorted(xs, alpha, tail, seed):
    x = torch.tensor(xs, dtype=torch.float64)
    perm = torch.randperm(x.numel(), generator=torch.Generator().manual_seed(seed))
    a = cvar(x.sort().values, alpha, tail=tail)
    b = cvar(x[perm], alpha, tail=tail)
    torch.testing.assert_close(a, b, rtol=0, atol=1e-9 * (1 + x.abs().max().item()))


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=1, max_size=40),
    st.floats(1e-3, 1.0),
)
def test_sign_identity(xs, alpha):
    x = torch.tensor(xs, dtype=torch.float64)
    torch.testing.assert_close(
        cvar(x, alpha, "upper"), -cvar(-x, alpha, "lower"), rtol=0, atol=1e-9 * (1 + x.abs().max())
    )


@pytest.mark.parametrize("bad", [0.0, -0.1, -1, 1.0001, 2.0, float("nan"), float("inf"), "a"])
def test_bad_alpha_raises(bad):
    with pytest.raises(ValueError, match="alpha"):
        cvar(torch.arange(4.0), bad)
    with pytest.raises(ValueError, match="alpha"):
        check_alpha(bad)


def test_bad_tail_and_shapes_raise():
    with pytest.raises(ValueError, match="tail"):
        cvar(torch.arange(4.0), 0.5, tail="left")
    with pytest.raises(ValueError, match="dimension"):
        cvar(torch.tensor(1.0), 0.5)
    with pytest.raises(ValueError, match="alpha"):
        cvar(torch.arange(4.0), torch.tensor([0.1, 0.2]))


def test_fractional_alpha_k_exact():
    x = torch.tensor([1.0, 2.0, 3.0, 4.0], dtype=torch.float64)
    # alpha*K = 1.5: all of 4 (mass .25) and half of 3 (mass .125)
    assert cvar(x, 0.375).item() == pytest.approx((4 * 0.25 + 3 * 0.125) / 0.375, abs=1e-12)
    # alpha*K = 0.4: a fraction of the worst atom only
    assert cvar(x, 0.1).item() == pytest.approx(4.0, abs=1e-12)
    assert cvar(x, 0.1, tail="lower").item() == pytest.approx(1.0, abs=1e-12)
    # K = 3, alpha = 0.5: 1/3 of mass at 9 and 1/6 at 5
    y = torch.tensor([5.0, 1.0, 9.0], dtype=torch.float64)
    assert cvar(y, 0.5).item() == pytest.approx((9 / 3 + 5 / 6) / 0.5, abs=1e-12)
    assert cvar(y, 0.5, tail="lower").item() == pytest.approx((1 / 3 + 5 / 6) / 0.5, abs=1e-12)
    # integer alpha*K: mean of the worst three of ten
    z = torch.arange(10.0, dtype=torch.float64)
    assert cvar(z, 0.3).item() == pytest.approx(8.0, abs=1e-12)


def test_alpha_one_is_mean_and_weights_match_repeats():
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(7, 5, generator=gen, dtype=torch.float64)
    torch.testing.assert_close(cvar(x, 1.0), x.mean(-1))
    torch.testing.assert_close(cvar(x, 1.0, tail="lower", dim=0), x.mean(0))
    atoms = torch.tensor([0.0, 1.0, 5.0], dtype=torch.float64)
    w = torch.tensor([0.5, 0.25, 0.25], dtype=torch.float64)
    repeated = torch.tensor([0.0, 0.0, 1.0, 5.0], dtype=torch.float64)
    for alpha in (0.1, 0.3, 0.6, 1.0):
        for tail in ("upper", "lower"):
            torch.testing.assert_close(
                cvar(atoms, alpha, tail=tail, weights=w), cvar(repeated, alpha, tail=tail)
            )
    with pytest.raises(ValueError, match="sum to 1"):
        cvar(atoms, 0.5, weights=torch.tensor([0.5, 0.5, 0.5]))
    with pytest.raises(ValueError, match="non-negative"):
        cvar(atoms, 0.5, weights=torch.tensor([1.5, -0.5, 0.0]))


def test_batched_dim_and_gradient():
    x = torch.randn(3, 8, 4, dtype=torch.float64, requires_grad=True)
    out = cvar(x, 0.25, dim=1)
    assert out.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            assert out[i, j].item() == pytest.approx(
                x[i, :, j].detach().topk(2).values.mean().item()
            )
    out.sum().backward()
    # the gradient puts 1/(alpha K) = 1/2 on each of the two worst atoms, 0 elsewhere
    assert torch.allclose(x.grad.sum(1), torch.ones(3, 4, dtype=torch.float64))
    assert set(x.grad.unique().tolist()) <= {0.0, 0.5}
