"""Quantile levels, the quantile-Huber loss and distributional TD targets (pure torch).

Conventions (the whole library uses them):

* a quantile critic predicts ``K`` atoms ``theta_1..theta_K`` of a return (or cost)
  distribution at the midpoint levels ``tau_i = (2i - 1) / (2K)`` (Dabney et al. 2018,
  "Distributional Reinforcement Learning with Quantile Regression", Lemma 2: the midpoints
  minimise the 1-Wasserstein distance of a K-atom quantile approximation);
* atoms live on the last dimension, ``[..., K]``;
* targets are samples ``[..., M]`` of the distribution to fit (in TD learning, the ``K'``
  atoms of the bootstrapped target distribution).
"""

from __future__ import annotations

import math
from typing import Literal

import torch
from torch.autograd.function import once_differentiable

from firl_torchrl.risk.cvar import check_alpha

__all__ = [
    "quantile_levels",
    "tail_quantile_levels",
    "quantile_huber_loss",
    "distributional_td_target",
    "QuantileHuberFunction",
    "check_kappa",
]


def quantile_levels(
    num_quantiles: int,
    *,
    dtype: torch.dtype | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    r"""Midpoint quantile levels :math:`\hat\tau_i = \frac{2i - 1}{2K}`, ``i = 1..K``.

    Reference: Dabney et al. 2018 (QR-DQN), Lemma 2.

    Args:
        num_quantiles: ``K >= 1``.

    Keyword Args:
        dtype: floating dtype (default: torch's default dtype).
        device: device of the result.

    Returns:
        tensor ``[K]``, strictly increasing in ``(0, 1)``, symmetric about 1/2.

    Examples:
        >>> from firl_torchrl.risk import quantile_levels
        >>> quantile_levels(4)
        tensor([0.1250, 0.3750, 0.6250, 0.8750])
    """
    if isinstance(num_quantiles, bool) or not isinstance(num_quantiles, int):
        raise TypeError(
            f"num_quantiles must be a positive int, got {num_quantiles!r} "
            f"({type(num_quantiles).__name__})."
        )
    if num_quantiles < 1:
        raise ValueError(f"num_quantiles must be >= 1, got num_quantiles={num_quantiles}.")
    i = torch.arange(1, num_quantiles + 1, dtype=torch.float64, device=device)
    taus = (2 * i - 1) / (2 * num_quantiles)
    return taus.to(dtype or torch.get_default_dtype())


def tail_quantile_levels(
    num_quantiles: int,
    alpha: float,
    *,
    dtype: torch.dtype | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    r"""Quantile levels spread evenly over the lower ``alpha``-tail, the last one at ``alpha``.

    .. math::

        \tau_i = \alpha\, \frac{i}{K}, \qquad i = 1..K \qquad (\alpha < 1),

    so that ``K`` atoms resolve the part of a distribution that ``CVaR_alpha`` reads
    (resolution ``alpha / K``: 0.625% at ``alpha = 0.1``, ``K = 16``, where the midpoint
    levels :func:`quantile_levels` put their lowest atom at 3.1%) and the last atom is the
    value at risk ``VaR_alpha`` that the Rockafellar-Uryasev formula
    (:func:`~firl_torchrl.risk.rockafellar_uryasev`) needs. Used by the nested-CVaR critic
    (:func:`~firl_torchrl.modules.make_nested_cvar_critic`,
    :class:`~firl_torchrl.objectives.NestedCVaR`). At ``alpha = 1`` (the mean: no tail and
    no VaR is needed) they are the midpoint levels :func:`quantile_levels` of the whole
    distribution.

    Args:
        num_quantiles: ``K >= 1``.
        alpha: the CVaR level in ``(0, 1]``.

    Keyword Args:
        dtype, device: of the result.

    Returns:
        tensor ``[K]``, strictly increasing in ``(0, alpha]``.

    Examples:
        >>> from firl_torchrl.risk import tail_quantile_levels
        >>> tail_quantile_levels(4, 0.1)
        tensor([0.0250, 0.0500, 0.0750, 0.1000])
    """
    mid = quantile_levels(num_quantiles, dtype=torch.float64, device=device)  # validates K
    a = check_alpha(alpha)
    if a == 1.0:
        return mid.to(dtype or torch.get_default_dtype())
    i = torch.arange(1, num_quantiles + 1, dtype=torch.float64, device=device)
    return (a * i / num_quantiles).to(dtype or torch.get_default_dtype())


def check_tail_levels(taus: torch.Tensor, alpha: float, name: str = "quantile_levels") -> None:
    """Check that ``taus`` are the levels :func:`tail_quantile_levels` gives for ``alpha``.

    The nested-CVaR critic reads its last atom as ``VaR_alpha``; levels made for another
    ``alpha`` (or the midpoint levels of a return critic) would silently read the wrong
    quantile.

    Raises:
        ValueError: naming ``name``, the levels and the fix.
    """
    taus = torch.as_tensor(taus, dtype=torch.float64)
    fix = f"use tail_quantile_levels(K, alpha={alpha}) or leave {name} unset"
    if taus.ndim != 1 or taus.numel() < 1:
        raise ValueError(f"{name} must be a 1-d tensor [K], got shape {tuple(taus.shape)}; {fix}.")
    if alpha == 1.0:
        ok = torch.allclose(taus, quantile_levels(taus.numel(), dtype=torch.float64), atol=1e-6)
    else:
        ok = bool(
            torch.isfinite(taus).all()
            and (taus > 0).all()
            and (taus[1:] > taus[:-1]).all()
            and abs(float(taus[-1]) - alpha) <= 1e-6
        )
    if not ok:
        shown = [round(float(t), 6) for t in taus[:8]]
        raise ValueError(
            f"{name}={shown}{' ...' if taus.numel() > 8 else ''} do not fit alpha={alpha}: "
            f"they must increase inside (0, alpha] and end at the VaR level alpha; {fix}."
        )


def check_kappa(kappa: float) -> float:
    """The quantile-Huber threshold ``kappa`` as a float ``>= 0`` (``0``: the pinball loss).

    Raises:
        ValueError: ``kappa`` is not a finite number ``>= 0``.
    """
    try:
        k = float(kappa)
    except (TypeError, ValueError):
        raise ValueError(f"kappa must be a number >= 0, got {kappa!r}.") from None
    if not math.isfinite(k) or k < 0:
        raise ValueError(
            f"kappa must be a finite number >= 0 (0 gives the pinball loss), got kappa={kappa!r}."
        )
    return k


def quantile_huber_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    taus: torch.Tensor,
    kappa: float = 1.0,
    *,
    quantile_reduction: Literal["sum", "mean"] = "sum",
) -> torch.Tensor:
    r"""Quantile-Huber loss of predicted quantiles against target samples.

    For every pair (predicted atom ``i``, target sample ``j``) with ``u_ij = y_j - theta_i``:

    .. math::

        \rho^\kappa_{\tau}(u) = |\tau - \mathbb{1}\{u < 0\}|\ \frac{L_\kappa(u)}{\kappa},
        \qquad
        L_\kappa(u) = \begin{cases} \tfrac12 u^2 & |u| \le \kappa \\
                                    \kappa (|u| - \tfrac12 \kappa) & \text{otherwise,}
                      \end{cases}

        \mathcal{L}(\theta, y) = \sum_{i=1}^{K} \frac{1}{M} \sum_{j=1}^{M}
            \rho^\kappa_{\tau_i}(y_j - \theta_i).

    Choices (implementations disagree; these are ours):

    * **divides by kappa**, as in IQN (Dabney et al. 2018b, eq. 3) and most modern code;
      QR-DQN (Dabney et al. 2018a, eq. 10) does not. With the division,
      ``L_kappa(u)/kappa -> |u|`` as ``kappa -> 0``, so ``kappa=0`` *is* the pure quantile
      (pinball) loss :math:`|\tau - \mathbb 1\{u<0\}|\,|u|` and the loss is continuous in
      ``kappa``; the gradient of a large error is ``tau`` or ``1 - tau`` whatever
      ``kappa``. At ``kappa=1`` both conventions agree.
    * **sums over predicted quantiles and averages over target samples** (QR-DQN / IQN),
      so the scale does not depend on the number of target samples. Pass
      ``quantile_reduction="mean"`` to average over the predicted quantiles too.
    * no reduction over batch dimensions: a :class:`~torchrl.objectives.LossModule` applies
      its own ``reduction`` and masks on top.
    * ``target`` is **not** detached here (a pure function); TD losses should pass
      ``target.detach()``.

    It runs as one fused autograd function with the analytic (sub)gradient: the ``[..., K, M]``
    pairs exist only during the forward pass and nothing pairwise is kept for the backward.
    Not twice differentiable.

    Args:
        pred: predicted quantiles ``[..., K]``.
        target: target samples ``[..., M]``; batch dimensions broadcast with ``pred``'s.
        taus: quantile levels of ``pred``, ``[K]`` (or broadcastable to ``pred``), in (0, 1).
        kappa: Huber threshold ``>= 0``; ``0`` gives the pinball loss.

    Keyword Args:
        quantile_reduction: ``"sum"`` (default) or ``"mean"`` over the ``K`` predicted atoms.

    Returns:
        the loss per batch element, shape ``broadcast(pred.shape[:-1], target.shape[:-1])``.

    Examples:
        >>> import torch
        >>> from firl_torchrl.risk import quantile_huber_loss, quantile_levels
        >>> taus = quantile_levels(2)  # [0.25, 0.75]
        >>> pred = torch.tensor([0.0, 0.0])
        >>> target = torch.tensor([1.0])
        >>> # u = 1 > 0 for both atoms: pinball = 0.25*1 + 0.75*1
        >>> quantile_huber_loss(pred, target, taus, kappa=0.0)
        tensor(1.)
        >>> # |u| <= kappa: 0.25*0.5 + 0.75*0.5
        >>> quantile_huber_loss(pred, target, taus, kappa=1.0)
        tensor(0.5000)
    """
    if not isinstance(pred, torch.Tensor) or not isinstance(target, torch.Tensor):
        raise TypeError(
            "pred and target must be torch.Tensors, got "
            f"{type(pred).__name__} and {type(target).__name__}."
        )
    if pred.ndim == 0 or target.ndim == 0:
        raise ValueError(
            "pred [..., K] and target [..., M] need a last dimension holding the atoms; got "
            f"pred.shape={tuple(pred.shape)}, target.shape={tuple(target.shape)}. Use "
            "x.unsqueeze(-1) for a single atom."
        )
    k = check_kappa(kappa)
    if quantile_reduction not in ("sum", "mean"):
        raise ValueError(f"quantile_reduction must be 'sum' or 'mean', got {quantile_reduction!r}.")
    taus = torch.as_tensor(taus, dtype=pred.dtype, device=pred.device)
    if taus.ndim == 0 or taus.shape[-1] != pred.shape[-1]:
        raise ValueError(
            f"taus must have the number of predicted quantiles on its last dim "
            f"(K={pred.shape[-1]}), got taus.shape={tuple(taus.shape)}. Use quantile_levels(K)."
        )
    if ((taus <= 0) | (taus >= 1)).any() or not torch.isfinite(taus).all():
        raise ValueError("taus must lie strictly inside (0, 1).")
    try:
        torch.broadcast_shapes(pred.shape[:-1], target.shape[:-1])
    except RuntimeError:
        raise ValueError(
            f"the batch dimensions of pred {tuple(pred.shape)} and target "
            f"{tuple(target.shape)} do not broadcast (atoms are on the last dim)."
        ) from None
    return QuantileHuberFunction.apply(pred, target, taus, k, quantile_reduction == "mean")


def _sum_to(grad: torch.Tensor, shape: torch.Size) -> torch.Tensor:
    """Sum a broadcast gradient back to ``shape`` (the inverse of broadcasting)."""
    if grad.shape == shape:
        return grad
    lead = grad.ndim - len(shape)
    dims = [*range(lead)]
    dims += [lead + i for i, n in enumerate(shape) if n == 1 and grad.shape[lead + i] != 1]
    return grad.sum(dims, keepdim=True).reshape(shape) if dims else grad.reshape(shape)


class QuantileHuberFunction(torch.autograd.Function):
    r"""Fused quantile-Huber kernel with its analytic gradient (no pairwise autograd graph).

    With ``u_ij = y_j - theta_i``, ``w_ij = |tau_i - 1{u_ij < 0}|``, ``c_ij = clip(u_ij,
    -kappa, kappa)`` and ``s`` = 1 (sum over atoms) or 1/K (mean):

    * ``L_kappa(u)/kappa = c (u - c/2) / kappa`` (``|u|`` at ``kappa = 0``);
    * ``d rho / d u = w c / kappa`` (``w sign(u)`` at ``kappa = 0``), with
      ``w c = (c + (2 tau - 1) |c|) / 2``, so
      ``dL/d theta_i = -(s/M) sum_j w_ij c_ij / kappa`` and
      ``dL/d y_j = (s/M) sum_i w_ij c_ij / kappa``.

    Only ``[..., K]`` and ``[..., M]`` gradients are stored, never the ``[..., K, M]`` pairs,
    so the backward pass is two elementwise products instead of a pairwise graph.
    """

    @staticmethod
    def forward(ctx, pred, target, taus, kappa: float, mean_over_atoms: bool):
        num_atoms, num_samples = pred.shape[-1], target.shape[-1]
        scale = 1.0 / num_samples / (num_atoms if mean_over_atoms else 1)
        if kappa > 0.0:
            scale /= kappa
        # six elementwise passes over the [..., K, M] pairs, none kept for the backward
        # (no boolean mask and no torch.where: both are slow on CPU)
        u = target.unsqueeze(-2) - pred.unsqueeze(-1)
        # c = kappa * dL_kappa/du: clip(u, -kappa, kappa), or sign(u) for the pinball loss
        c = torch.sign(u) if kappa == 0.0 else u.clamp(-kappa, kappa)
        if kappa > 0.0:
            u.sub_(c, alpha=0.5)  # L_kappa(u) = c (u - c/2); |u| = sign(u) u when kappa = 0
        # w c = tau c (c >= 0) or (1 - tau) c (c < 0) = (c + (2 tau - 1) |c|) / 2; the 1/2
        # is folded into the scale
        wc = torch.addcmul(c, c.abs(), 2.0 * taus.unsqueeze(-1) - 1.0)
        scale *= 0.5
        loss = torch.linalg.vecdot(wc.flatten(-2), u.flatten(-2)).mul_(scale)
        needs = ctx.needs_input_grad
        if needs[0] or needs[1]:
            ctx.save_for_backward(
                wc.sum(-1).mul_(-scale) if needs[0] else None,
                wc.sum(-2).mul_(scale) if needs[1] else None,
            )
            ctx.shapes = (pred.shape, target.shape)
            ctx.dtypes = (pred.dtype, target.dtype)
        return loss

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_loss):
        grad_pred, grad_target = ctx.saved_tensors
        (pred_shape, target_shape), (pred_dtype, target_dtype) = ctx.shapes, ctx.dtypes
        g = grad_loss.unsqueeze(-1)
        if grad_pred is not None:  # (pred and target may differ in dtype: promoted above)
            grad_pred = _sum_to(grad_pred * g, pred_shape).to(pred_dtype)
        if grad_target is not None:
            grad_target = _sum_to(grad_target * g, target_shape).to(target_dtype)
        return grad_pred, grad_target, None, None, None


def distributional_td_target(
    reward: torch.Tensor,
    next_quantiles: torch.Tensor,
    gamma: float | torch.Tensor,
    terminated: torch.Tensor,
) -> torch.Tensor:
    r"""One-step distributional Bellman target, atom by atom.

    .. math::

        y_{t,i} = r_t + \gamma\,(1 - \mathrm{terminated}_t)\, Z_i(x_{t+1})

    (Bellemare et al. 2017; Dabney et al. 2018). Bootstraps on **truncation** (``done`` but
    not ``terminated``: the episode was cut, the state still has a future) and not on
    **termination**.

    Args:
        reward: ``[..., 1]`` (or ``[...]``, unsqueezed).
        next_quantiles: ``[..., K]`` atoms of the target distribution at the next state.
        gamma: discount, scalar or broadcastable to ``reward``.
        terminated: boolean ``[..., 1]`` (or ``[...]``).

    Returns:
        ``[..., K]`` target atoms.

    Examples:
        >>> import torch
        >>> from firl_torchrl.risk import distributional_td_target
        >>> distributional_td_target(
        ...     torch.tensor([1.0]), torch.tensor([0.0, 2.0]), 0.5, torch.tensor([False])
        ... )
        tensor([1., 2.])
    """
    if reward.ndim == next_quantiles.ndim - 1:
        reward = reward.unsqueeze(-1)
    if terminated.ndim == next_quantiles.ndim - 1:
        terminated = terminated.unsqueeze(-1)
    if reward.shape[-1] != 1 or terminated.shape[-1] != 1:
        raise ValueError(
            "reward and terminated must have a trailing singleton dim (TorchRL's [..., 1]); "
            f"got reward.shape={tuple(reward.shape)}, terminated.shape={tuple(terminated.shape)}."
        )
    not_terminated = (~terminated.bool()).to(next_quantiles.dtype)
    return reward + gamma * not_terminated * next_quantiles
