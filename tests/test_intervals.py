"""Confidence intervals of the evaluation table: closed forms, properties, bad input."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from firl_torchrl.evaluation import bootstrap_cvar_interval, episode_intervals, wilson_interval
from firl_torchrl.risk import cvar


@pytest.mark.parametrize(
    ("k", "n", "low", "high"),
    # Newcombe (1998), Statistics in Medicine 17(8), Table I, method 3 (Wilson score)
    [
        (81, 263, 0.2553, 0.3662),
        (15, 148, 0.0624, 0.1605),
        (0, 20, 0.0, 0.1611),
        (1, 29, 0.0061, 0.1718),
    ],
)
def test_wilson_matches_the_textbook_values(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=1e-4) and hi == pytest.approx(high, abs=1e-4)


def test_wilson_closed_form_at_the_edges():
    # k = 0: [0, z^2 / (n + z^2)]; k = n mirrors it
    z = 1.959963984540054
    assert wilson_interval(0, 50) == pytest.approx((0.0, z * z / (50 + z * z)))
    assert wilson_interval(50, 50) == pytest.approx((50 / (50 + z * z), 1.0))


@settings(max_examples=200, deadline=None)
@given(
    n=st.integers(1, 10_000),
    frac=st.floats(0.0, 1.0),
    confidence=st.floats(0.5, 0.999),
)
def test_wilson_contains_the_estimate_and_stays_in_the_unit_interval(n, frac, confidence):
    k = round(frac * n)
    lo, hi = wilson_interval(k, n, confidence)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


@settings(max_examples=100, deadline=None)
@given(n=st.integers(1, 2000), frac=st.floats(0.0, 1.0), factor=st.integers(2, 10))
def test_wilson_shrinks_with_n_and_grows_with_confidence(n, frac, factor):
    k = round(frac * n)
    lo, hi = wilson_interval(k, n)
    lo2, hi2 = wilson_interval(k * factor, n * factor)  # same rate, more episodes
    assert hi2 - lo2 < hi - lo
    lo9, hi9 = wilson_interval(k, n, 0.99)
    assert lo9 <= lo and hi <= hi9


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(successes=0, n=0), "n must be >= 1.*n=0"),
        (dict(successes=3, n=-2), "n must be >= 1"),
        (dict(successes=-1, n=10), r"successes must lie in \[0, n\].*successes=-1"),
        (dict(successes=11, n=10), r"successes must lie in \[0, n\] = \[0, 10\].*successes=11"),
        (dict(successes=1.5, n=10), "successes must be an int"),
        (dict(successes=1, n=10, confidence=1.0), r"confidence must be a number in \(0, 1\)"),
        (dict(successes=1, n=10, confidence=0.0), "confidence=0.0"),
    ],
)
def test_wilson_bad_input_names_the_parameter(kwargs, match):
    with pytest.raises(ValueError, match=match):
        wilson_interval(**kwargs)


def test_wilson_takes_tensor_counts():
    flags = torch.tensor([True, False, True, True])
    assert wilson_interval(flags.sum(), flags.numel()) == wilson_interval(3, 4)


def _costs(n: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return 10.0 + 3.0 * torch.randn(n, generator=g, dtype=torch.float64)


def test_bootstrap_contains_the_point_cvar_of_a_large_sample():
    x = _costs(5000)
    point = float(cvar(x, 0.1, tail="upper"))
    lo, hi = bootstrap_cvar_interval(x, 0.1, num_resamples=500)
    assert lo < point < hi
    assert hi - lo < 0.2 * point  # 500 tail atoms pin it down


def test_bootstrap_is_reproducible_with_the_same_seed_and_a_generator():
    x = _costs(800)
    a = bootstrap_cvar_interval(x, 0.1, num_resamples=300, seed=3)
    assert a == bootstrap_cvar_interval(x, 0.1, num_resamples=300, seed=3)
    assert a != bootstrap_cvar_interval(x, 0.1, num_resamples=300, seed=4)
    g = torch.Generator().manual_seed(3)
    assert a == bootstrap_cvar_interval(x, 0.1, num_resamples=300, generator=g)


def test_bootstrap_narrows_with_more_episodes():
    widths = []  # the mean width over three samples of each size
    for n in (300, 3000, 30000):
        total = 0.0
        for s in range(3):
            lo, hi = bootstrap_cvar_interval(_costs(n, s), 0.1, 200)
            total += hi - lo
        widths.append(total / 3)
    assert widths[0] > widths[1] > widths[2]
    # about 1/sqrt(n): a tenfold sample shrinks the width about 3.2x
    assert 2.0 < widths[1] / widths[2] < 5.0


def test_bootstrap_of_a_constant_sample_is_a_point_and_alpha_one_is_the_mean():
    assert bootstrap_cvar_interval(torch.full((50,), 7.0), 0.1) == (7.0, 7.0)
    x = _costs(4000)
    lo, hi = bootstrap_cvar_interval(x, 1.0, num_resamples=400)
    mean, se = float(x.mean()), float(x.std() / math.sqrt(x.numel()))
    assert lo == pytest.approx(mean - 1.96 * se, rel=0.05)
    assert hi == pytest.approx(mean + 1.96 * se, rel=0.05)


def test_bootstrap_draws_large_samples_in_batches_reproducibly():
    # 30,000 costs x 300 resamples exceed one batch of indices: still one seeded answer
    x = _costs(30_000)
    a = bootstrap_cvar_interval(x, 0.1, 300)
    assert a == bootstrap_cvar_interval(x.clone(), 0.1, 300)
    assert bootstrap_cvar_interval(x.tolist(), 0.1, 300) == pytest.approx(a, rel=1e-5)


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        (([], 0.1), {}, "costs is empty"),
        ((torch.tensor([1.0, math.nan]), 0.1), {}, "costs must be finite"),
        ((torch.ones(4), 0.0), {}, r"alpha must lie in \(0, 1\].*alpha=0.0"),
        ((torch.ones(4), 1.5), {}, "alpha=1.5"),
        ((torch.ones(4), 0.1), dict(confidence=1.2), "confidence=1.2"),
        ((torch.ones(4), 0.1), dict(num_resamples=0), "num_resamples=0"),
    ],
)
def test_bootstrap_bad_input_names_the_parameter(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        bootstrap_cvar_interval(*args, **kwargs)


def test_episode_intervals_pool_the_seeds():
    g = torch.Generator().manual_seed(0)
    eps = TensorDict(
        {
            "success": torch.rand(3, 400, generator=g) < 0.9,
            "fall": torch.rand(3, 400, generator=g) < 0.05,
            "cost": torch.rand(3, 400, generator=g) * 5,
        },
        [3, 400],
    )
    out = episode_intervals(eps, alpha=0.1, num_resamples=200)
    assert out["episodes"] == 1200
    assert out["success_rate"] == pytest.approx(float(eps["success"].float().mean()))
    k = int(eps["fall"].sum())
    assert (out["fall_rate_ci_low"], out["fall_rate_ci_high"]) == wilson_interval(k, 1200)
    assert out["cvar_cost"] == pytest.approx(float(cvar(eps["cost"].reshape(-1), 0.1)))
    assert out["cvar_cost_ci_low"] < out["cvar_cost"] < out["cvar_cost_ci_high"]
