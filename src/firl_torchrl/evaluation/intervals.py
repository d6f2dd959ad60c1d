r"""Confidence intervals of the evaluation metrics (pure functions; torch for the bootstrap).

* :func:`wilson_interval`: the Wilson score interval of a binomial proportion (success and
  fall rates: ``k`` of ``n`` episodes);
* :func:`bootstrap_cvar_interval`: the percentile bootstrap over episodes of the upper-tail
  ``CVaR_alpha`` of the episode costs (:func:`firl_torchrl.risk.cvar`);
* :func:`episode_intervals`: both, for the pooled episodes of an evaluation (the comparison
  table's cells).

The intervals are over *evaluation episodes* given fixed (trained) policies: they say how
well ``n`` episodes pin down the policy's rate or CVaR, not how much another training seed
would change it (that is the spread over seeds).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from statistics import NormalDist
from typing import Any

import torch
from tensordict import TensorDictBase

from firl_torchrl.risk import cvar

__all__ = ["bootstrap_cvar_interval", "episode_intervals", "wilson_interval"]

#: resamples of :func:`bootstrap_cvar_interval` unless told otherwise
NUM_RESAMPLES = 2000
#: resamples drawn per batch (bounds the ``[batch, n]`` index tensor's memory)
_BATCH_ELEMENTS = 1 << 22


def _check_confidence(confidence: Any) -> float:
    ok = isinstance(confidence, (int, float)) and not isinstance(confidence, bool)
    if not (ok and math.isfinite(confidence) and 0.0 < confidence < 1.0):
        raise ValueError(
            f"confidence must be a number in (0, 1), the interval's coverage, got "
            f"confidence={confidence!r}; pass e.g. confidence=0.95."
        )
    return float(confidence)


def _z(confidence: float) -> float:
    """The two-sided standard-normal quantile ``z_{1 - (1 - c) / 2}``."""
    return NormalDist().inv_cdf(0.5 + confidence / 2.0)


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    r"""Wilson score interval of a binomial proportion.

    With ``\hat p = k / n`` and ``z`` the ``1 - (1 - c) / 2`` standard-normal quantile
    (1.96 for ``c = 0.95``), the interval is the set of ``p`` whose score test does not
    reject ``\hat p``:

    .. math::

        \frac{\hat p + \frac{z^2}{2n}}{1 + \frac{z^2}{n}} \pm \frac{z}{1 + \frac{z^2}{n}}
        \sqrt{\frac{\hat p (1 - \hat p)}{n} + \frac{z^2}{4 n^2}}.

    It always contains ``\hat p``, lies within ``[0, 1]``, and keeps close to nominal
    coverage at small ``n`` and at rates near 0 or 1, where the normal (Wald) interval
    ``\hat p \pm z \sqrt{\hat p (1 - \hat p) / n}`` collapses to a point.

    See "Probable inference, the law of succession, and statistical inference" by Wilson
    (1927), J. Am. Stat. Assoc. 22(158); "Interval estimation for a binomial proportion" by
    Brown, Cai & DasGupta (2001), Statistical Science 16(2); the textbook values below are
    Newcombe (1998), Statistics in Medicine 17(8), Table I.

    Args:
        successes: ``k``, the number of successes (an int in ``[0, n]``).
        n: the number of trials (an int ``>= 1``).
        confidence: the coverage ``c`` in ``(0, 1)``.

    Returns:
        ``(low, high)``, floats with ``0 <= low <= k / n <= high <= 1``.

    Raises:
        ValueError: ``n <= 0``, ``successes`` outside ``[0, n]``, non-integers, or
            ``confidence`` outside ``(0, 1)``; the message names the parameter and value.

    Examples:
        >>> low, high = wilson_interval(81, 263)  # Newcombe (1998): 0.2553, 0.3662
        >>> round(low, 4), round(high, 4)
        (0.2553, 0.3662)
        >>> low, high = wilson_interval(0, 20)  # no success: the interval still has width
        >>> round(low, 4), round(high, 4)
        (0.0, 0.1611)
    """
    c = _check_confidence(confidence)
    for name, value in (("n", n), ("successes", successes)):
        if isinstance(value, torch.Tensor) and value.numel() == 1:
            value = value.item()
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(
                f"{name} must be an int (a count of episodes), got {name}={value!r}; "
                f"pass e.g. int(success.sum())."
            )
        if name == "n":
            n = value
        else:
            successes = value
    if n <= 0:
        raise ValueError(
            f"n must be >= 1 (the number of trials), got n={n!r}; an interval of no episodes "
            f"is undefined: evaluate at least one episode."
        )
    if not 0 <= successes <= n:
        raise ValueError(
            f"successes must lie in [0, n] = [0, {n}], got successes={successes!r}; count "
            f"the successes of the same n episodes."
        )
    z = _z(c)
    p = successes / n
    z2n = z * z / n
    centre = (p + z2n / 2.0) / (1.0 + z2n)
    half = z / (1.0 + z2n) * math.sqrt(p * (1.0 - p) / n + z2n / (4.0 * n))
    # clamp rounding only: mathematically low <= p <= high and both in [0, 1]
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


def _as_costs(costs: torch.Tensor | Sequence[float]) -> torch.Tensor:
    x = costs if isinstance(costs, torch.Tensor) else torch.as_tensor(costs)
    x = x.detach().reshape(-1)
    if x.numel() == 0:
        raise ValueError(
            "costs is empty: the bootstrap needs at least one episode cost; pass the "
            "per-episode costs (e.g. result['deterministic', 'episodes', 'cost'])."
        )
    if not x.is_floating_point():
        x = x.to(torch.float64)
    if not torch.isfinite(x).all():
        raise ValueError(
            f"costs must be finite, got {int((~torch.isfinite(x)).sum())} NaN/inf of "
            f"{x.numel()}; drop or fix those episodes first."
        )
    return x


def bootstrap_cvar_interval(
    costs: torch.Tensor | Sequence[float],
    alpha: float,
    num_resamples: int = NUM_RESAMPLES,
    confidence: float = 0.95,
    *,
    seed: int = 0,
    generator: torch.Generator | None = None,
) -> tuple[float, float]:
    r"""Percentile-bootstrap interval of the upper-tail ``CVaR_alpha`` of episode costs.

    Draw ``B = num_resamples`` resamples ``x^{*b}`` of the ``n`` costs with replacement,
    compute ``\theta^{*b} = \mathrm{CVaR}_\alpha(x^{*b})`` (the mean of the worst
    ``alpha``-fraction, :func:`firl_torchrl.risk.cvar` with ``tail="upper"``, all ``B`` at
    once as one ``[B, n]`` tensor), and return the ``(1 - c) / 2`` and ``(1 + c) / 2``
    quantiles of ``\theta^{*}``:

    .. math::

        \big[\hat\theta^{*}_{(1 - c)/2},\ \hat\theta^{*}_{(1 + c)/2}\big].

    The resampling unit is the episode, so the interval is over episodes given the policy.
    Seeded and deterministic: the same ``costs``, ``alpha``, ``num_resamples`` and ``seed``
    (or a generator in the same state) give the same interval. Tail statistics converge
    slowly: with ``alpha n`` below about 10 atoms the interval is rough.

    See "An Introduction to the Bootstrap" by Efron & Tibshirani (1993), ch. 13 (the
    percentile interval); "Optimization of conditional value-at-risk" by Rockafellar &
    Uryasev (2000) (CVaR).

    Args:
        costs: the ``n`` episode costs (any shape, flattened; ``n >= 1``, finite).
        alpha: tail fraction in ``(0, 1]`` (``1``: the mean).
        num_resamples: ``B >= 1``.
        confidence: the coverage ``c`` in ``(0, 1)``.

    Keyword Args:
        seed: seeds a fresh ``torch.Generator`` (ignored when ``generator`` is given).
        generator: draw the resamples from this generator instead (it advances).

    Returns:
        ``(low, high)``, floats.

    Raises:
        ValueError: empty or non-finite ``costs``, ``alpha`` outside ``(0, 1]``,
            ``confidence`` outside ``(0, 1)`` or ``num_resamples < 1``; the message names
            the parameter and value.

    Examples:
        >>> import torch
        >>> costs = torch.arange(1000, dtype=torch.float64)  # CVaR_0.1 = mean(900..999) = 949.5
        >>> low, high = bootstrap_cvar_interval(costs, 0.1, seed=0)
        >>> bool(low < 949.5 < high), (low, high) == bootstrap_cvar_interval(costs, 0.1, seed=0)
        (True, True)
    """
    from firl_torchrl.risk import check_alpha

    a = check_alpha(alpha)
    c = _check_confidence(confidence)
    if isinstance(num_resamples, bool) or not isinstance(num_resamples, int) or num_resamples < 1:
        raise ValueError(
            f"num_resamples must be an int >= 1, got num_resamples={num_resamples!r}; pass "
            f"e.g. num_resamples={NUM_RESAMPLES}."
        )
    x = _as_costs(costs)
    n = x.numel()
    if generator is None:
        generator = torch.Generator().manual_seed(int(seed))
    batch = max(1, _BATCH_ELEMENTS // n)
    stats = []
    for start in range(0, num_resamples, batch):
        b = min(batch, num_resamples - start)
        idx = torch.randint(0, n, (b, n), generator=generator, device=x.device)
        stats.append(cvar(x[idx], a, tail="upper"))
    theta = torch.cat(stats).to(torch.float64)
    q = torch.tensor([(1.0 - c) / 2.0, (1.0 + c) / 2.0], dtype=torch.float64, device=x.device)
    low, high = torch.quantile(theta, q).tolist()
    return low, high


def episode_intervals(
    episodes: TensorDictBase,
    alpha: float = 0.1,
    confidence: float = 0.95,
    num_resamples: int = NUM_RESAMPLES,
    seed: int = 0,
) -> dict[str, float | int]:
    """Pooled rates and CVaR of ``episodes`` (every dim pooled) with their intervals.

    Args:
        episodes: a TensorDict ``[..., E]`` with ``success``, ``fall`` (bool) and ``cost``
            (the ``"episodes"`` entry of :func:`~firl_torchrl.evaluation.summarize_episodes`,
            e.g. ``result["deterministic", "episodes"]``, ``[S, E]``: the seeds are pooled).
        alpha: CVaR level of the cost.
        confidence, num_resamples, seed: as in :func:`bootstrap_cvar_interval`.

    Returns:
        ``{"episodes": n, "success_rate": k / n, "success_rate_ci_low": ...,
        "success_rate_ci_high": ..., "fall_rate": ..., "fall_rate_ci_low": ...,
        "fall_rate_ci_high": ..., "cvar_cost": ..., "cvar_cost_ci_low": ...,
        "cvar_cost_ci_high": ...}``: Wilson intervals for the rates, the percentile
        bootstrap over episodes for the CVaR.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> eps = TensorDict({"success": torch.tensor([[True, False], [True, True]]),
        ...                   "fall": torch.tensor([[False, True], [False, False]]),
        ...                   "cost": torch.tensor([[1.0, 9.0], [2.0, 3.0]])}, [2, 2])
        >>> out = episode_intervals(eps, alpha=0.25)
        >>> out["episodes"], out["success_rate"], out["fall_rate"], out["cvar_cost"]
        (4, 0.75, 0.25, 9.0)
    """
    success = episodes.get("success").reshape(-1).bool()
    fall = episodes.get("fall").reshape(-1).bool()
    cost = _as_costs(episodes.get("cost"))
    n = int(success.numel())
    out: dict[str, float | int] = {"episodes": n}
    for name, flag in (("success_rate", success), ("fall_rate", fall)):
        k = int(flag.sum())
        out[name] = k / n if n else math.nan
        out[f"{name}_ci_low"], out[f"{name}_ci_high"] = wilson_interval(k, n, confidence)
    out["cvar_cost"] = float(cvar(cost, alpha, tail="upper"))
    out["cvar_cost_ci_low"], out["cvar_cost_ci_high"] = bootstrap_cvar_interval(
        cost, alpha, num_resamples, confidence, seed=seed
    )
    return out
