"""Quantile (distributional) critic builders.

The critic maps an observation to ``K`` atoms of the return distribution ``Z(x)`` at the
midpoint levels :func:`~firl_torchrl.risk.quantile_levels`; the atoms are written to
``"state_value_quantiles"`` with shape ``[..., K]``. Atoms may cross: every consumer
(:func:`~firl_torchrl.risk.cvar`, the losses) sorts them or treats them as samples.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import MLP

from firl_torchrl.keys import STATE_VALUE, STATE_VALUE_QUANTILES, VALUE_TARGET_QUANTILES

__all__ = [
    "STATE_VALUE",
    "STATE_VALUE_QUANTILES",
    "VALUE_TARGET_QUANTILES",
    "make_nested_cvar_critic",
    "make_quantile_critic",
    "orthogonal_init_",
]


def orthogonal_init_(module: nn.Module, gain: float = 1.0, last_gain: float | None = None) -> None:
    """Orthogonal weights and zero biases for every materialised ``nn.Linear`` of ``module``.

    The initialisation of TorchRL's PPO MuJoCo example. ``last_gain`` (if given) is used for
    the last linear layer. Lazy layers (``in_features=None``) are left at their default
    initialisation.
    """
    linears = [m for m in module.modules() if isinstance(m, nn.Linear)]
    for i, layer in enumerate(linears):
        if nn.parameter.is_lazy(layer.weight):
            continue
        g = last_gain if (last_gain is not None and i == len(linears) - 1) else gain
        nn.init.orthogonal_(layer.weight, g)
        if layer.bias is not None:
            nn.init.zeros_(layer.bias)


def make_quantile_critic(
    num_quantiles: int = 32,
    *,
    in_keys: Sequence[NestedKey] = ("observation",),
    out_key: NestedKey = STATE_VALUE_QUANTILES,
    in_features: int | None = None,
    num_cells: Sequence[int] = (64, 64),
    activation_class: type[nn.Module] | Callable = nn.Tanh,
    last_layer_gain: float = 0.01,
    device: torch.device | str | None = None,
) -> TensorDictModule:
    """Build a quantile critic: an MLP with ``num_quantiles`` outputs as a TensorDictModule.

    Several ``in_keys`` are concatenated on the last dimension (TorchRL's :class:`MLP`
    does this). With ``in_features`` given, the layers get the orthogonal initialisation of
    TorchRL's PPO example (gain 1, and ``last_layer_gain`` on the output layer, so the
    initial atoms are small and close together); with ``in_features=None`` the first
    layer is lazy and keeps its default initialisation.

    Args:
        num_quantiles: ``K``, the number of atoms (levels ``(2i-1)/(2K)``).

    Keyword Args:
        in_keys: observation keys read.
        out_key: where the atoms ``[..., K]`` are written.
        in_features: total input width; ``None`` for a lazy first layer.
        num_cells: hidden widths.
        activation_class: hidden activation.
        last_layer_gain: orthogonal gain of the output layer.
        device: parameter device.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_quantile_critic
        >>> critic = make_quantile_critic(8, in_features=3)
        >>> td = critic(TensorDict({"observation": torch.randn(5, 3)}, [5]))
        >>> td["state_value_quantiles"].shape
        torch.Size([5, 8])
    """
    if isinstance(num_quantiles, bool) or not isinstance(num_quantiles, int) or num_quantiles < 1:
        raise ValueError(f"num_quantiles must be a positive int, got {num_quantiles!r}.")
    in_keys = [in_keys] if isinstance(in_keys, str) else list(in_keys)
    if not in_keys:
        raise ValueError("in_keys must name at least one observation key.")
    mlp = MLP(
        in_features=in_features,
        out_features=num_quantiles,
        num_cells=list(num_cells),
        activation_class=activation_class,
        device=device,
    )
    orthogonal_init_(mlp, gain=1.0, last_gain=last_layer_gain)
    return TensorDictModule(mlp, in_keys=in_keys, out_keys=[out_key])


class _SplitHead(nn.Module):
    """``[..., K + 1] -> ([..., K], [..., 1])``: the tail atoms and the CVaR head."""

    def __init__(self, num_quantiles: int) -> None:
        super().__init__()
        self.num_quantiles = num_quantiles

    def forward(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return out[..., : self.num_quantiles], out[..., self.num_quantiles :]


def make_nested_cvar_critic(
    num_quantiles: int = 16,
    *,
    in_keys: Sequence[NestedKey] = ("observation",),
    quantiles_key: NestedKey = STATE_VALUE_QUANTILES,
    value_key: NestedKey = STATE_VALUE,
    in_features: int | None = None,
    num_cells: Sequence[int] = (64, 64),
    activation_class: type[nn.Module] | Callable = nn.Tanh,
    last_layer_gain: float = 0.01,
    device: torch.device | str | None = None,
) -> TensorDictModule:
    """Build the nested-CVaR critic: ``K`` tail atoms and a CVaR head from one MLP.

    One MLP with ``K + 1`` outputs, written as

    * ``quantiles_key`` (``"state_value_quantiles"``) ``[..., K]``: quantiles of the
      **one-step target** ``y = r + gamma (1 - terminated) V_alpha(x')`` at the tail levels
      :func:`~firl_torchrl.risk.tail_quantile_levels` ``alpha i / K`` (the last atom is
      ``VaR_alpha``);
    * ``value_key`` (``"state_value"``) ``[..., 1]``: ``V_alpha(x) = CVaR_alpha`` of that
      target, learned by least squares on the Rockafellar-Uryasev target (see
      :class:`~firl_torchrl.objectives.NestedCVaR`).

    ``alpha`` is not a property of the network: the loss and the estimator that train and
    read it fix the levels (and check that they agree).

    Args:
        num_quantiles: ``K >= 1`` tail atoms.

    Keyword Args:
        in_keys: observation keys read (concatenated).
        quantiles_key, value_key: output keys.
        in_features, num_cells, activation_class, last_layer_gain, device: as in
            :func:`make_quantile_critic`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_nested_cvar_critic
        >>> critic = make_nested_cvar_critic(8, in_features=3)
        >>> td = critic(TensorDict({"observation": torch.randn(5, 3)}, [5]))
        >>> td["state_value_quantiles"].shape, td["state_value"].shape
        (torch.Size([5, 8]), torch.Size([5, 1]))
    """
    if isinstance(num_quantiles, bool) or not isinstance(num_quantiles, int) or num_quantiles < 1:
        raise ValueError(
            f"num_quantiles must be a positive int (the number of tail atoms K >= 1), got "
            f"num_quantiles={num_quantiles!r}."
        )
    in_keys = [in_keys] if isinstance(in_keys, str) else list(in_keys)
    if not in_keys:
        raise ValueError("in_keys must name at least one observation key.")
    mlp = MLP(
        in_features=in_features,
        out_features=num_quantiles + 1,
        num_cells=list(num_cells),
        activation_class=activation_class,
        device=device,
    )
    orthogonal_init_(mlp, gain=1.0, last_gain=last_layer_gain)
    return TensorDictModule(
        nn.Sequential(mlp, _SplitHead(num_quantiles)),
        in_keys=in_keys,
        out_keys=[quantiles_key, value_key],
    )
