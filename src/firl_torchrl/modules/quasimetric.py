r"""A quasimetric critic: PPO's value as minus a learned quasimetric to a goal latent.

Quasimetric RL (QRL, Wang, Torralba, Isola & Zhang, ICML 2023) models the optimal cost-to-go
of goal-reaching as a quasimetric, ``V*(x; g) = -d_theta(phi(x), phi(g))``, with ``d`` an
*interval quasimetric embedding* (IQE, Wang & Isola, ICLR 2023): asymmetric,
``d(z, z) = 0`` and ``d(x, z) <= d(x, y) + d(y, z)`` for every latent, by construction.

The MuJoCo tasks here have no goal input (the goal is "distance along the slope"), so the
baseline is the goal-free variant: **one learned goal latent** ``g`` shared by all states and
a learned value offset ``b``,

.. math:: V(x) = b - d(\phi(x), g), \quad d = d_\text{IQE} + d_\text{sym},

(``d_sym``: the Euclidean part of a metric residual network, MRN, on its own latent reals; it
keeps the gradient alive where every IQE interval is empty),

fitted by PPO's GAE regression like any scalar critic (:func:`make_quasimetric_critic`; the
recipe ``method=quasimetric_ppo``). QRL's own objective (maximise ``d`` to sampled goals
under the local constraint ``d(x, x') <= c(x, x')``) needs goal states and is not used.

The pure functions: :func:`interval_union_length` (the measure of a union of intervals,
differentiable in the endpoints), :func:`iqe` (the per-component IQE distances) and
:func:`iqe_maxmean` (the max-mean reduction of the components, a quasimetric for
``w`` in ``[0, 1]``) and :func:`iqe_mrn_distance` (IQE plus the symmetric part).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn

from firl_torchrl.keys import STATE_VALUE

__all__ = [
    "QuasimetricValue",
    "interval_union_length",
    "iqe",
    "iqe_maxmean",
    "iqe_mrn_distance",
    "make_quasimetric_critic",
]


def interval_union_length(start: torch.Tensor, end: torch.Tensor) -> torch.Tensor:
    r"""Lebesgue measure of ``\bigcup_i [start_i, end_i]`` over the last dimension.

    An interval with ``end_i <= start_i`` is empty. The union is swept over the ``2m``
    sorted endpoints: ``coverage_t`` = number of open intervals after endpoint ``t``; the
    length is ``sum_t [coverage_t > 0] (p_{t+1} - p_t)`` (differentiable in the endpoints
    almost everywhere).

    Args:
        start, end: ``[..., m]`` interval endpoints (broadcastable).

    Returns:
        ``[...]`` the union's length (``>= 0``).

    Examples:
        >>> interval_union_length(torch.tensor([0.0, 1.0, 5.0]), torch.tensor([2.0, 3.0, 4.0]))
        tensor(3.)
    """
    start, end = torch.broadcast_tensors(start, end)
    valid = (end > start).to(start.dtype)
    points = torch.cat([start, end], dim=-1)
    delta = torch.cat([valid, -valid], dim=-1)
    order = points.argsort(dim=-1)
    p = points.gather(-1, order)
    coverage = delta.gather(-1, order).cumsum(-1)
    gaps = p[..., 1:] - p[..., :-1]
    # round-off of the cumulative sum of +-1 is exact in floats: > 0.5 means >= 1 open
    return (gaps * (coverage[..., :-1] > 0.5).to(gaps.dtype)).sum(-1)


def iqe(x: torch.Tensor, y: torch.Tensor, components: int) -> torch.Tensor:
    r"""The interval quasimetric embedding's per-component distances (Wang & Isola 2023).

    The latents are split into ``components`` groups of ``m = n / components`` reals; for
    group ``j``, ``d_j(x, y) = | \bigcup_i [x_{ji}, \max(x_{ji}, y_{ji})] |``, the length of
    the union of the intervals from ``x`` up to ``y`` (:func:`interval_union_length`). Each
    ``d_j`` is a quasimetric: ``d_j(x, x) = 0``, ``d_j >= 0``, the triangle inequality holds
    (``[x, z] \subseteq [x, max(x, y)] \cup [y, max(y, z)]``), and ``d_j(x, y) != d_j(y, x)``
    in general.

    Args:
        x, y: ``[..., n]`` latents (broadcastable), ``n`` divisible by ``components``.
        components: the number of groups ``k``.

    Returns:
        ``[..., k]`` the component distances.

    Examples:
        >>> iqe(torch.tensor([0.0, 0.0]), torch.tensor([1.0, -1.0]), components=1)
        tensor([1.])
        >>> iqe(torch.tensor([1.0, -1.0]), torch.tensor([0.0, 0.0]), components=1)
        tensor([1.])
        >>> iqe(torch.tensor([0.0, 0.0]), torch.tensor([2.0, 1.0]), components=1)  # union [0, 2]
        tensor([2.])
    """
    if not (isinstance(components, int) and components >= 1):
        raise ValueError(f"components must be a positive int, got components={components!r}.")
    x, y = torch.broadcast_tensors(x, y)
    n = x.shape[-1]
    if n % components:
        raise ValueError(
            f"the latent width {n} must be divisible by components={components}; "
            f"pick components among the divisors of {n}."
        )
    xs = x.unflatten(-1, (components, n // components))
    ys = y.unflatten(-1, (components, n // components))
    return interval_union_length(xs, torch.maximum(xs, ys))


def iqe_maxmean(
    x: torch.Tensor, y: torch.Tensor, components: int, w: torch.Tensor | float = 0.5
) -> torch.Tensor:
    r"""IQE distance with the max-mean reduction: ``w max_j d_j + (1 - w) mean_j d_j``.

    For ``w`` in ``[0, 1]`` a convex combination of two quasimetrics (the max and the mean of
    the :func:`iqe` components), hence a quasimetric.

    Args:
        x, y: ``[..., n]`` latents (broadcastable).
        components: the number of IQE groups.
        w: the weight of the max (``[0, 1]``; a tensor keeps it learnable).

    Returns:
        ``[...]`` the distance ``d(x, y)``.

    Examples:
        >>> iqe_maxmean(torch.tensor([0.0, 0.0]), torch.tensor([1.0, 3.0]), components=2)
        tensor(2.5000)
    """
    w = torch.as_tensor(w, dtype=x.dtype)
    if not bool(((w >= 0) & (w <= 1)).all()):
        raise ValueError(f"w must lie in [0, 1] (the max's weight), got w={w}.")
    d = iqe(x, y, components)
    return w * d.amax(-1) + (1 - w) * d.mean(-1)


def iqe_mrn_distance(
    x: torch.Tensor,
    y: torch.Tensor,
    components: int,
    sym_dim: int,
    w: torch.Tensor | float = 0.5,
) -> torch.Tensor:
    r"""``d(x, y) = d_IQE(x_a, y_a) + ||x_s - y_s||_2``: IQE plus a symmetric part.

    The latents' first ``n - sym_dim`` reals ``x_a`` go to :func:`iqe_maxmean`; the last
    ``sym_dim`` reals ``x_s`` to the Euclidean distance, the symmetric component of the
    metric residual network (MRN, Liu et al. 2022). A sum of quasimetrics is a quasimetric.
    The Euclidean part keeps a gradient where every IQE interval is empty (``x_a >= y_a``),
    which would otherwise stay at ``d = 0`` for good. ``sym_dim = 0``: IQE alone.

    Args:
        x, y: ``[..., n]`` latents (broadcastable).
        components: the IQE groups of the first ``n - sym_dim`` reals.
        sym_dim: reals of the symmetric part (``>= 0``).
        w: the IQE max-mean weight.

    Returns:
        ``[...]`` the distance.

    Examples:
        >>> x, y = torch.tensor([0.0, 0.0, 0.0]), torch.tensor([1.0, 3.0, 4.0])
        >>> iqe_mrn_distance(x, y, components=2, sym_dim=1)  # 2.5 + |0 - 4|
        tensor(6.5000)
    """
    if not (isinstance(sym_dim, int) and 0 <= sym_dim < x.shape[-1]):
        raise ValueError(
            f"sym_dim must be an int in [0, {x.shape[-1]}) (the latent width), got "
            f"sym_dim={sym_dim!r}."
        )
    if sym_dim == 0:
        return iqe_maxmean(x, y, components, w)
    x, y = torch.broadcast_tensors(x, y)
    n = x.shape[-1] - sym_dim
    sym = (x[..., n:] - y[..., n:]).pow(2).sum(-1).clamp_min(1e-12).sqrt()
    return iqe_maxmean(x[..., :n], y[..., :n], components, w) + sym


class QuasimetricValue(nn.Module):
    r"""``V(x) = b - d(phi(x), g)``: a value bounded above by ``b`` (the goal's value).

    ``phi`` is an MLP encoder, ``g`` a learned goal latent, ``d`` is
    :func:`iqe_mrn_distance` (IQE with the max-mean weight ``w = sigmoid(w_logit)``, plus
    a ``sym_dim``-real symmetric part), ``b = offset_scale * b_raw`` a learned offset.
    Input ``[..., obs]``, output ``[..., 1]``.

    ``V <= b`` everywhere, so ``b`` must reach the largest return. Adam moves a parameter by
    about ``lr`` per step whatever its gradient's size: with ``lr = 3e-4`` an unscaled ``b``
    would rise by about 5 in PPO's 15,000 updates of 100k MuJoCo frames, far below the
    Hopper's returns of about 100; ``offset_scale`` (default 1000) lets it move 1000x faster.

    Args:
        encoder: ``[..., obs] -> [..., components * dim_per_component + sym_dim]``.
        components: IQE groups ``k``.
        dim_per_component: reals per group ``m``.
        sym_dim: reals of the symmetric part (0: IQE alone).
        offset_scale: the scale of ``b``'s parameter (``> 0``).
    """

    def __init__(
        self,
        encoder: nn.Module,
        components: int,
        dim_per_component: int,
        sym_dim: int = 16,
        offset_scale: float = 1000.0,
    ) -> None:
        super().__init__()
        _check_sizes(components, dim_per_component, sym_dim, offset_scale)
        self.offset_scale = float(offset_scale)
        self.encoder = encoder
        self.components = components
        self.sym_dim = sym_dim
        self.goal = nn.Parameter(torch.zeros(components * dim_per_component + sym_dim))
        self.offset_raw = nn.Parameter(torch.zeros(1))
        self.w_logit = nn.Parameter(torch.zeros(()))

    def distance(self, obs: torch.Tensor) -> torch.Tensor:
        """``d(phi(obs), g)`` ``[..., 1]``."""
        z = self.encoder(obs)
        w = torch.sigmoid(self.w_logit)
        return iqe_mrn_distance(z, self.goal, self.components, self.sym_dim, w).unsqueeze(-1)

    @property
    def offset(self) -> torch.Tensor:
        """``b`` ``[1]``, the value at the goal (an upper bound of ``V``)."""
        return self.offset_scale * self.offset_raw

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.offset - self.distance(obs)


def _check_sizes(components: Any, dim_per_component: Any, sym_dim: Any, offset_scale: Any) -> None:
    for name, value, low in (
        ("components", components, 1),
        ("dim_per_component", dim_per_component, 1),
        ("sym_dim", sym_dim, 0),
    ):
        if not (isinstance(value, int) and value >= low):
            raise ValueError(f"{name} must be an int >= {low}, got {name}={value!r}.")
    if not (isinstance(offset_scale, (int, float)) and offset_scale > 0):
        raise ValueError(
            f"offset_scale must be a positive number, got offset_scale={offset_scale!r}."
        )


def make_quasimetric_critic(
    *,
    in_keys: Sequence[NestedKey] = ("observation",),
    out_key: NestedKey = STATE_VALUE,
    in_features: int,
    num_cells: Sequence[int] = (64, 64),
    components: int = 16,
    dim_per_component: int = 8,
    sym_dim: int = 16,
    offset_scale: float = 1000.0,
    activation_class: type[nn.Module] | Callable = nn.Tanh,
    device: torch.device | str | None = None,
) -> TensorDictModule:
    """Build the quasimetric critic (:class:`QuasimetricValue`) as a TensorDictModule.

    It writes ``"state_value"`` ``[..., 1]`` like TorchRL's ``ValueOperator``, so TorchRL's
    ``ClipPPOLoss`` and ``GAE`` take it unchanged (``method.critic=quasimetric``). The
    encoder is TorchRL's ``MLP`` with the PPO example's orthogonal initialisation and a
    small output gain (0.01): the initial latents sit near ``g = 0``, so ``V`` starts near
    ``b = 0`` like PPO's critic.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> critic = make_quasimetric_critic(in_features=3, components=4, dim_per_component=2)
        >>> critic(TensorDict({"observation": torch.randn(5, 3)}, [5]))["state_value"].shape
        torch.Size([5, 1])
    """
    from torchrl.modules import MLP

    from firl_torchrl.modules.critics import orthogonal_init_

    in_keys = [in_keys] if isinstance(in_keys, str) else list(in_keys)
    if not in_keys:
        raise ValueError("in_keys must name at least one observation key.")
    _check_sizes(components, dim_per_component, sym_dim, offset_scale)
    encoder = MLP(
        in_features=in_features,
        out_features=components * dim_per_component + sym_dim,
        num_cells=list(num_cells),
        activation_class=activation_class,
        device=device,
    )
    orthogonal_init_(encoder, gain=1.0, last_gain=0.01)
    value = QuasimetricValue(encoder, components, dim_per_component, sym_dim, offset_scale)
    value = value.to(device)
    return TensorDictModule(value, in_keys=in_keys, out_keys=[out_key])
