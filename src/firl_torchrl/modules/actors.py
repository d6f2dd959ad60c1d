"""Actor builders used by the losses and recipes (TorchRL's PPO example, as functions).

Both return a :class:`~torchrl.modules.ProbabilisticActor` that samples an action and writes
its log-probability (``return_log_prob=True``), which is what
:class:`~torchrl.objectives.ClipPPOLoss`, :class:`~firl_torchrl.objectives.FiRLNestedLoss` and
:class:`~firl_torchrl.objectives.CVaRPPOLoss` read.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Literal

import torch
from tensordict.nn import (
    AddStateIndependentNormalScale,
    InteractionType,
    NormalParamExtractor,
    TensorDictModule,
)
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, OneHotCategorical, ProbabilisticActor, TanhNormal

from firl_torchrl.modules.critics import orthogonal_init_

__all__ = ["make_tanh_normal_actor", "make_categorical_actor"]


def _in_keys(in_keys: NestedKey | Sequence[NestedKey]) -> list[NestedKey]:
    keys = [in_keys] if isinstance(in_keys, str) else list(in_keys)
    if not keys:
        raise ValueError("in_keys must name at least one observation key.")
    return keys


def make_tanh_normal_actor(
    action_spec: TensorSpec | None = None,
    *,
    action_dim: int | None = None,
    low: float | torch.Tensor = -1.0,
    high: float | torch.Tensor = 1.0,
    in_keys: NestedKey | Sequence[NestedKey] = ("observation",),
    in_features: int | None = None,
    num_cells: Sequence[int] = (64, 64),
    activation_class: type[nn.Module] | Callable = nn.Tanh,
    scale: Literal["state_independent", "state_dependent"] = "state_independent",
    scale_lb: float = 1e-4,
    device: torch.device | str | None = None,
) -> ProbabilisticActor:
    """A TanhNormal policy, as in TorchRL's PPO MuJoCo example.

    ``MLP -> (loc, scale) -> TanhNormal(low, high)``, sampling at random by default
    (``default_interaction_type=RANDOM``; losses switch to deterministic sampling
    themselves). ``scale="state_independent"`` (the example's choice) learns one log-std
    per action dim (:class:`AddStateIndependentNormalScale`); ``"state_dependent"`` lets
    the MLP output it (:class:`NormalParamExtractor`).

    Args:
        action_spec: a bounded continuous spec; gives ``action_dim``, ``low`` and ``high``
            and is attached to the actor.

    Keyword Args:
        action_dim: action width when no spec is given.
        low, high: action bounds when no spec is given.
        in_keys: observation keys (concatenated).
        in_features: total input width (``None``: lazy first layer).
        num_cells: hidden widths.
        activation_class: hidden activation.
        scale: how the std is produced (see above).
        scale_lb: lower bound of the std.
        device: parameter device.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_tanh_normal_actor
        >>> actor = make_tanh_normal_actor(action_dim=2, in_features=3)
        >>> td = actor(TensorDict({"observation": torch.randn(4, 3)}, [4]))
        >>> td["action"].shape, td["action_log_prob"].shape
        (torch.Size([4, 2]), torch.Size([4]))
        >>> bool(td["action"].abs().max() <= 1)
        True
    """
    if action_spec is not None:
        action_dim = action_spec.shape[-1]
        space = getattr(action_spec, "space", None)
        if space is None or not hasattr(space, "low"):
            raise ValueError(
                "action_spec must be a bounded continuous spec (e.g. Bounded) so that the "
                f"TanhNormal bounds are known; got {type(action_spec).__name__}."
            )
        low, high = _shared_bound(space.low, action_dim), _shared_bound(space.high, action_dim)
    if action_dim is None or int(action_dim) < 1:
        raise ValueError(f"give action_spec or a positive action_dim, got action_dim={action_dim}.")
    if scale not in ("state_independent", "state_dependent"):
        raise ValueError(f"scale must be 'state_independent' or 'state_dependent', got {scale!r}.")
    keys = _in_keys(in_keys)
    out = action_dim if scale == "state_independent" else 2 * action_dim
    mlp = MLP(
        in_features=in_features,
        out_features=out,
        num_cells=list(num_cells),
        activation_class=activation_class,
        device=device,
    )
    orthogonal_init_(mlp, gain=1.0)
    if scale == "state_independent":
        head = AddStateIndependentNormalScale(action_dim, scale_lb=scale_lb, device=device)
    else:
        head = NormalParamExtractor(scale_lb=scale_lb)
    net = TensorDictModule(nn.Sequential(mlp, head), in_keys=keys, out_keys=["loc", "scale"])
    return ProbabilisticActor(
        net,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high, "tanh_loc": False},
        return_log_prob=True,
        default_interaction_type=InteractionType.RANDOM,
    )


def _shared_bound(bound: torch.Tensor, action_dim: int) -> torch.Tensor:
    """A batched env's ``[*batch, action_dim]`` bound as one ``[action_dim]`` row when every
    env has the same bounds (the same distribution; a minibatch of any size then broadcasts
    against it, which ``torch.compile`` of the loss needs), else unchanged."""
    rows = bound.reshape(-1, action_dim)
    return rows[0].clone() if bool((rows == rows[0]).all()) else bound


def make_categorical_actor(
    num_actions: int,
    *,
    in_keys: NestedKey | Sequence[NestedKey] = ("observation",),
    in_features: int | None = None,
    num_cells: Sequence[int] = (64, 64),
    activation_class: type[nn.Module] | Callable = nn.Tanh,
    one_hot: bool = False,
    action_spec: TensorSpec | None = None,
    device: torch.device | str | None = None,
) -> ProbabilisticActor:
    """A categorical policy over ``num_actions`` discrete actions.

    ``MLP -> logits -> Categorical`` (integer actions ``[...]``) or, with ``one_hot=True``,
    TorchRL's :class:`~torchrl.modules.OneHotCategorical` (one-hot actions
    ``[..., num_actions]``, what TorchRL's ``OneHot`` specs expect).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_categorical_actor
        >>> actor = make_categorical_actor(3, in_features=4, num_cells=())
        >>> td = actor(TensorDict({"observation": torch.randn(6, 4)}, [6]))
        >>> td["action"].shape, td["action"].dtype
        (torch.Size([6]), torch.int64)
    """
    if isinstance(num_actions, bool) or not isinstance(num_actions, int) or num_actions < 2:
        raise ValueError(f"num_actions must be an int >= 2, got {num_actions!r}.")
    keys = _in_keys(in_keys)
    mlp = MLP(
        in_features=in_features,
        out_features=num_actions,
        num_cells=list(num_cells),
        activation_class=activation_class,
        device=device,
    )
    orthogonal_init_(mlp, gain=1.0, last_gain=0.01)
    net = TensorDictModule(mlp, in_keys=keys, out_keys=["logits"])
    return ProbabilisticActor(
        net,
        in_keys=["logits"],
        spec=action_spec,
        distribution_class=OneHotCategorical if one_hot else torch.distributions.Categorical,
        return_log_prob=True,
        default_interaction_type=InteractionType.RANDOM,
    )
