"""firl_torchrl.risk.quantile: levels, the quantile-Huber loss, TD targets, and quantile
regression converging to the true quantiles of a known mixture."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from firl_torchrl.risk import distributional_td_target, quantile_huber_loss, quantile_levels


def test_quantile_levels_are_midpoints():
    for k in (1, 2, 5, 32):
        taus = quantile_levels(k, dtype=torch.float64)
        expected = torch.tensor(
            [(2 * i - 1) / (2 * k) for i in range(1, k + 1)], dtype=torch.float64
        )
        torch.testing.assert_close(taus, expected, rtol=0, atol=0)
        torch.testing.assert_close(taus + taus.flip(0), torch.ones(k, dtype=torch.float64))
    assert quantile_levels(3).dtype == torch.get_default_dtype()
    with pytest.raises(ValueError, match="num_quantiles"):
        quantile_levels(0)
    with pytest.raises(TypeError, match="num_quantiles"):
        quantile_levels(2.0)


def _pinball(pred, target, taus):
    u = target.unsqueeze(-2) - pred.unsqueeze(-1)
    w = (taus.unsqueeze(-1) - (u < 0).to(u.dtype)).abs()
    return (w * u.abs()).mean(-1).sum(-1)


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 8), st.integers(1, 8), st.integers(0, 2**31 - 1))
def test_kappa_zero_is_pinball_and_kappa_limit_is_continuous(k, m, seed):
    gen = torch.Generator().manual_seed(seed)
    pred = torch.randn(3, k, generator=gen, dtype=torch.float64)
    target = torch.randn(3, m, generator=gen, dtype=torch.float64) * 3
    taus = quantile_levels(k, dtype=torch.float64)
    exact = _pinball(pred, target, taus)
    torch.testing.assert_close(quantile_huber_loss(pred, target, taus, kappa=0.0), exact)
    # divides by kappa: L_kappa(u)/kappa -> |u|, the gap is at most kappa/2 per pair
    near = quantile_huber_loss(pred, target, taus, kappa=1e-6)
    assert torch.all((exact - near).abs() <= 1e-6 * k)
    assert torch.all(near <= exact + 1e-12)


def test_known_values_and_conventions():
    taus = quantile_levels(2, dtype=torch.float64)  # .25, .75
    pred = torch.tensor([0.0, 0.0], dtype=torch.float64)
    # small error (|u| <= kappa): |tau - 1{u<0}| * 0.5 u^2 / kappa, summed over atoms
    t = torch.tensor([0.5], dtype=torch.float64)
    assert quantile_huber_loss(pred, t, taus, kappa=1.0).item() == pytest.approx(0.125)
    assert quantile_huber_loss(pred, t, taus, kappa=2.0).item() == pytest.approx(0.0625)
    # large error: (|u| - kappa/2), negative u weighted by 1 - tau
    t = torch.tensor([-3.0], dtype=torch.float64)
    assert quantile_huber_loss(pred, t, taus, kappa=1.0).item() == pytest.approx(
        0.75 * 2.5 + 0.25 * 2.5
    )
    # mean over target samples, sum (or mean) over predicted atoms
    t = torch.tensor([-3.0, 0.5], dtype=torch.float64)
    both = quantile_huber_loss(pred, t, taus, kappa=1.0)
    assert both.item() == pytest.approx((2.5 + 0.125) / 2)
    mean_k = quantile_huber_loss(pred, t, taus, kappa=1.0, quantile_reduction="mean")
    assert mean_k.item() == pytest.approx(both.item() / 2)


def test_zero_at_perfect_fit_positive_otherwise_and_batch_shapes():
    taus = quantile_levels(4)
    x = torch.randn(5, 4)
    assert torch.all(quantile_huber_loss(x, x[..., :1].expand(5, 1), taus) >= 0)
    same = torch.full((5, 4), 2.0)
    assert torch.all(quantile_huber_loss(same, torch.full((5, 3), 2.0), taus) == 0)
    # batch dims broadcast, the result keeps them
    out = quantile_huber_loss(torch.randn(2, 1, 4), torch.randn(1, 6, 7), taus)
    assert out.shape == (2, 6)


def test_gradient_is_quantile_subgradient():
    """For kappa=0 the gradient in theta_i is -(tau_i - P_hat(y < theta_i))."""
    taus = quantile_levels(3, dtype=torch.float64)
    pred = torch.tensor([0.5, 1.5, 2.5], dtype=torch.float64, requires_grad=True)
    target = torch.tensor([0.0, 1.0, 2.0, 3.0], dtype=torch.float64)
    quantile_huber_loss(pred, target, taus, kappa=0.0).backward()
    frac_below = (target.unsqueeze(0) < pred.detach().unsqueeze(1)).double().mean(1)
    torch.testing.assert_close(pred.grad, -(taus - frac_below))


def _reference_quantile_huber(pred, target, taus, kappa, reduction="sum"):
    """The textbook formula, written pair by pair with autograd (the fused kernel's oracle)."""
    u = target.unsqueeze(-2) - pred.unsqueeze(-1)
    weight = torch.abs(taus.unsqueeze(-1) - (u.detach() < 0).to(u.dtype))
    if kappa == 0:
        huber = u.abs()
    else:
        huber = torch.where(u.abs() <= kappa, 0.5 * u**2, kappa * (u.abs() - 0.5 * kappa))
        huber = huber / kappa
    per_atom = (weight * huber).mean(-1)
    return per_atom.sum(-1) if reduction == "sum" else per_atom.mean(-1)


@pytest.mark.parametrize("kappa", [0.0, 0.5, 1.0, 3.0])
@pytest.mark.parametrize("reduction", ["sum", "mean"])
@pytest.mark.parametrize(
    "pred_shape, target_shape", [((5, 4), (5, 6)), ((2, 1, 4), (1, 3, 7)), ((4,), (3, 2))]
)
def test_fused_kernel_matches_the_pairwise_formula_and_its_gradients(
    kappa, reduction, pred_shape, target_shape
):
    """Value, d/dpred and d/dtarget (with broadcasting) equal the autograd of the formula."""
    g = torch.Generator().manual_seed(0)
    taus = quantile_levels(pred_shape[-1], dtype=torch.float64)
    pred = (2 * torch.randn(pred_shape, generator=g, dtype=torch.float64)).requires_grad_()
    target = (2 * torch.randn(target_shape, generator=g, dtype=torch.float64)).requires_grad_()
    out = quantile_huber_loss(pred, target, taus, kappa, quantile_reduction=reduction)
    ref = _reference_quantile_huber(pred, target, taus, kappa, reduction)
    torch.testing.assert_close(out, ref)
    seed = torch.randn(out.shape, generator=g, dtype=torch.float64)
    grads = torch.autograd.grad((out * seed).sum(), (pred, target))
    ref_grads = torch.autograd.grad((ref * seed).sum(), (pred, target))
    for got, want in zip(grads, ref_grads):
        torch.testing.assert_close(got, want)
    if kappa > 0:  # smooth: finite differences agree too
        assert torch.autograd.gradcheck(
            lambda p, t: quantile_huber_loss(p, t, taus, kappa, quantile_reduction=reduction),
            (pred, target),
        )


def test_fused_kernel_gradients_keep_each_input_dtype():
    taus = quantile_levels(4)
    pred = torch.randn(3, 4, requires_grad=True)
    target = torch.randn(3, 5, dtype=torch.float64, requires_grad=True)
    quantile_huber_loss(pred, target, taus).sum().backward()
    assert (pred.grad.dtype, target.grad.dtype) == (torch.float32, torch.float64)


def test_fused_kernel_leaves_its_inputs_untouched_and_works_without_grad():
    taus = quantile_levels(4)
    pred, target = torch.randn(3, 4), torch.randn(3, 5)
    before = (pred.clone(), target.clone())
    with torch.no_grad():
        out = quantile_huber_loss(pred, target, taus)
    torch.testing.assert_close(out, _reference_quantile_huber(pred, target, taus, 1.0))
    torch.testing.assert_close((pred, target), before)


def test_bad_inputs_raise():
    taus = quantile_levels(3)
    with pytest.raises(ValueError, match="kappa"):
        quantile_huber_loss(torch.zeros(3), torch.zeros(2), taus, kappa=-1.0)
    with pytest.raises(ValueError, match="kappa"):
        quantile_huber_loss(torch.zeros(3), torch.zeros(2), taus, kappa=float("nan"))
    with pytest.raises(ValueError, match="taus"):
        quantile_huber_loss(torch.zeros(4), torch.zeros(2), taus)
    with pytest.raises(ValueError, match="taus"):
        quantile_huber_loss(torch.zeros(3), torch.zeros(2), torch.tensor([0.0, 0.5, 1.0]))
    with pytest.raises(ValueError, match="last dimension"):
        quantile_huber_loss(torch.tensor(0.0), torch.zeros(2), taus[:1])
    with pytest.raises(ValueError, match="broadcast"):
        quantile_huber_loss(torch.zeros(2, 3), torch.zeros(5, 2), taus)
    with pytest.raises(ValueError, match="quantile_reduction"):
        quantile_huber_loss(torch.zeros(3), torch.zeros(2), taus, quantile_reduction="max")


def _mixture_quantiles(taus: torch.Tensor) -> torch.Tensor:
    """Quantiles of 0.7 N(0, 1) + 0.3 N(5, 0.5^2), by bisection on the CDF."""

    def cdf(x):
        return 0.7 * torch.special.ndtr(x) + 0.3 * torch.special.ndtr((x - 5.0) / 0.5)

    lo = torch.full_like(taus, -10.0)
    hi = torch.full_like(taus, 10.0)
    for _ in range(80):
        mid = (lo + hi) / 2
        below = cdf(mid) < taus
        lo = torch.where(below, mid, lo)
        hi = torch.where(below, hi, mid)
    return (lo + hi) / 2


def _sample_mixture(n: int, gen: torch.Generator) -> torch.Tensor:
    comp = torch.rand(n, generator=gen, dtype=torch.float64) < 0.3
    z = torch.randn(n, generator=gen, dtype=torch.float64)
    return torch.where(comp, 5.0 + 0.5 * z, z)


@pytest.mark.parametrize("kappa, tol", [(0.0, 0.04), (0.05, 0.06)])
def test_quantile_regression_converges_to_mixture_quantiles(kappa, tol):
    """K free parameters fitted by SGD on fresh mixture samples reach the true quantiles
    at the midpoint levels. Measured max errors (seeds 0-2): 0.009-0.022 for kappa=0 (SGD
    noise), 0.024-0.025 for kappa=0.05 (the Huber part biases towards expectiles)."""
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    k = 10
    taus = quantile_levels(k, dtype=torch.float64)
    theta = torch.zeros(k, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([theta], lr=0.05)
    steps = 800
    sched = torch.optim.lr_scheduler.LinearLR(opt, 1.0, 0.02, total_iters=steps)
    for _ in range(steps):
        y = _sample_mixture(1024, gen)
        loss = quantile_huber_loss(theta, y, taus, kappa=kappa)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    truth = _mixture_quantiles(taus)
    err = (theta.detach() - truth).abs()
    assert err.max().item() < tol, (theta.detach(), truth)
    # the fit separates the modes: 7 atoms near N(0, 1), 3 near N(5, 0.25)
    assert torch.all(theta.detach()[:7] < 2.5) and torch.all(theta.detach()[7:] > 3.5)


def test_distributional_td_target_truncation_vs_termination():
    reward = torch.tensor([[1.0], [1.0]])
    nxt = torch.tensor([[0.0, 2.0], [0.0, 2.0]])
    terminated = torch.tensor([[False], [True]])
    y = distributional_td_target(reward, nxt, 0.5, terminated)
    torch.testing.assert_close(y, torch.tensor([[1.0, 2.0], [1.0, 1.0]]))
    # unsqueezed forms accepted
    y2 = distributional_td_target(reward.squeeze(-1), nxt, 0.5, terminated.squeeze(-1))
    torch.testing.assert_close(y, y2)
    with pytest.raises(ValueError, match="singleton"):
        distributional_td_target(torch.zeros(2, 2), torch.zeros(2, 3), 0.9, terminated)
    assert math.isclose(float(y.mean()), 1.25)
