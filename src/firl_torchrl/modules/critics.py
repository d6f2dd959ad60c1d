"""Every critic of the recipes, as TensorDict modules on one MLP builder (``_mlp``).

* :func:`make_scalar_critic`: ``V(x)`` (``"state_value"`` ``[..., 1]``), PPO's critic;
* :func:`make_quantile_critic`: ``K`` atoms of the return distribution ``Z(x)`` at the
  midpoint levels :func:`~firl_torchrl.risk.quantile_levels` (``"state_value_quantiles"``
  ``[..., K]``);
* :func:`make_nested_cvar_critic`: the nested-CVaR critic, ``V_alpha(x)`` and ``K`` tail atoms
  at :func:`~firl_torchrl.risk.tail_quantile_levels`, state-only or action-conditioned
  (:class:`NestedCVaRQCritic`, which also writes the mean ``m(x, a)``);
* :func:`make_risk_premium_critic`: :class:`RiskPremiumCritic`, ``V(x)`` and the event head at
  ``(x, a)`` (:class:`PremiumEventHead`: event logit, ``y_other``, ``y_event``;
  :class:`TwoPartEventHead`, optionally on :class:`RandomFourierFeatures`).

Atoms may cross: every consumer (:func:`~firl_torchrl.risk.cvar`, the losses) sorts them or
treats them as samples. The key names are those of :mod:`firl_torchrl.keys`.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import MLP, ValueOperator

from firl_torchrl.keys import (
    PREMIUM_EVENT_LOGIT,
    PREMIUM_Y_EVENT,
    PREMIUM_Y_OTHER,
    STATE_ACTION_MEAN,
    STATE_VALUE,
    STATE_VALUE_QUANTILES,
    VALUE_TARGET_QUANTILES,
)

__all__ = [
    "STATE_ACTION_MEAN",
    "STATE_VALUE",
    "STATE_VALUE_QUANTILES",
    "VALUE_TARGET_QUANTILES",
    "NestedCVaRQCritic",
    "PremiumEventHead",
    "PREMIUM_EVENT_LOGIT",
    "PREMIUM_Y_EVENT",
    "PREMIUM_Y_OTHER",
    "RandomFourierFeatures",
    "RiskPremiumCritic",
    "TwoPartEventHead",
    "make_risk_premium_critic",
    "make_nested_cvar_critic",
    "make_quantile_critic",
    "make_scalar_critic",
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


def _mlp(
    in_features: int | None,
    out_features: int,
    num_cells: Sequence[int],
    activation_class: type[nn.Module] | Callable,
    last_layer_gain: float,
    device: torch.device | str | None,
) -> MLP:
    """TorchRL's :class:`MLP` with the PPO example's orthogonal initialisation."""
    mlp = MLP(
        in_features=in_features,
        out_features=out_features,
        num_cells=list(num_cells),
        activation_class=activation_class,
        device=device,
    )
    orthogonal_init_(mlp, gain=1.0, last_gain=last_layer_gain)
    return mlp


def make_scalar_critic(
    *,
    in_keys: Sequence[NestedKey] = ("observation",),
    out_key: NestedKey = STATE_VALUE,
    in_features: int | None = None,
    num_cells: Sequence[int] = (64, 64),
    activation_class: type[nn.Module] | Callable = nn.Tanh,
    last_layer_gain: float = 0.01,
    device: torch.device | str | None = None,
) -> ValueOperator:
    """Build PPO's scalar critic: TorchRL's :class:`ValueOperator` around an MLP with one output.

    The network of TorchRL's PPO example (hidden ``num_cells``, ``activation_class``,
    orthogonal weights with gain 1 and ``last_layer_gain`` on the output layer), writing
    ``V(x)`` ``[..., 1]`` under ``out_key``. The recipes' ``method.critic=scalar``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_scalar_critic
        >>> critic = make_scalar_critic(in_features=3)
        >>> critic(TensorDict({"observation": torch.randn(5, 3)}, [5]))["state_value"].shape
        torch.Size([5, 1])
    """
    in_keys = [in_keys] if isinstance(in_keys, str) else list(in_keys)
    if not in_keys:
        raise ValueError("in_keys must name at least one observation key.")
    mlp = _mlp(in_features, 1, num_cells, activation_class, last_layer_gain, device)
    return ValueOperator(mlp, in_keys=in_keys, out_keys=[out_key])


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
    mlp = _mlp(in_features, num_quantiles, num_cells, activation_class, last_layer_gain, device)
    return TensorDictModule(mlp, in_keys=in_keys, out_keys=[out_key])


class _SplitHead(nn.Module):
    """``[..., K + 1] -> ([..., K], [..., 1])``: the tail atoms and the CVaR head."""

    def __init__(self, num_quantiles: int) -> None:
        super().__init__()
        self.num_quantiles = num_quantiles

    def forward(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return out[..., : self.num_quantiles], out[..., self.num_quantiles :]


class NestedCVaRQCritic(TensorDictModuleBase):
    """The action-conditioned nested-CVaR critic: ``V_alpha(x)`` and the tail of ``y | x, a``.

    Two MLPs. ``value_net`` maps the observation to ``V_alpha(x)`` (``value_key``, ``[..., 1]``).
    ``atoms_net`` maps the observation and the action (one-hot for ``num_actions`` discrete
    actions, as is for continuous ones) to the mean ``m(x, a)`` of the one-step target
    ``y = r + gamma (1 - terminated) V_alpha(x')`` given the action (``mean_key``,
    ``[..., 1]``) and ``K`` atoms at its tail levels (``quantiles_key``, ``[..., K]``). Where the
    input has no action (the next state of a transition, all the bootstrap needs) only
    ``V_alpha`` is written.

    Why condition on the action. With the state-only critic, CVaR is taken over the action's
    randomness too, and the Rockafellar-Uryasev advantage ``q + min(y - q, 0)/alpha - V`` is
    the same (``q - V``) for every action outside the worst ``alpha`` tail: the actor can push
    tail actions down but never prefers a better action that it rarely takes (a detour). With
    the VaR atom of ``y | x, a``, the advantage is ``CVaR_alpha[y | x, a] - V(x)`` in
    expectation and ranks actions by their own nested CVaR, the quantity the exact operator
    ``min_u { c + gamma CVaR_alpha[V(X') | x, u] }`` compares. The estimator clips the VaR atom
    at ``m(x, a)``: where ``y | x, a`` is nearly a point mass (a deterministic move), an atom
    above it lowers the RU target by ``(1/alpha - 1)`` times the overshoot, and a least-squares
    mean converges faster than a quantile. Built by :func:`make_nested_cvar_critic` with
    ``num_actions=`` or ``action_dim=``.
    """

    def __init__(
        self,
        value_net: nn.Module,
        atoms_net: nn.Module,
        *,
        in_keys: Sequence[NestedKey],
        action_key: NestedKey,
        num_actions: int | None,
        quantiles_key: NestedKey,
        value_key: NestedKey,
        mean_key: NestedKey,
    ) -> None:
        super().__init__()
        self.value_net, self.atoms_net = value_net, atoms_net
        self.obs_keys = list(in_keys)
        self.action_key, self.num_actions = action_key, num_actions
        self.in_keys = [*self.obs_keys, action_key]
        self.out_keys = [quantiles_key, value_key, mean_key]

    @property
    def mean_key(self) -> NestedKey:
        """Where ``m(x, a)`` is written (the estimator clips the VaR atom at it, the losses
        regress it onto ``y`` by least squares)."""
        return self.out_keys[2]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = [tensordict.get(k) for k in self.obs_keys]
        obs = obs[0] if len(obs) == 1 else torch.cat(obs, -1)
        tensordict.set(self.out_keys[1], self.value_net(obs))
        action = tensordict.get(self.action_key, None)
        if action is not None:
            if self.num_actions is not None and not action.is_floating_point():
                action = nn.functional.one_hot(action.long(), self.num_actions)
            out = self.atoms_net(torch.cat((obs, action.to(obs.dtype)), -1))
            tensordict.set(self.out_keys[2], out[..., :1])
            tensordict.set(self.out_keys[0], out[..., 1:])
        return tensordict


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
    num_actions: int | None = None,
    action_dim: int | None = None,
    action_key: NestedKey = "action",
    mean_key: NestedKey = STATE_ACTION_MEAN,
    device: torch.device | str | None = None,
) -> TensorDictModule | NestedCVaRQCritic:
    """Build the nested-CVaR critic: ``K`` tail atoms and a CVaR head.

    With ``num_actions`` (discrete) or ``action_dim`` (continuous) the tail atoms are those of
    ``y`` given the action: a :class:`NestedCVaRQCritic` (see there for why). Without, one MLP
    of the state:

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
            :func:`make_quantile_critic` (``in_features``: the observation width).
        num_actions: discrete actions (integer or one-hot ``action_key``).
        action_dim: width of a continuous ``action_key``.
        action_key, mean_key: the action read and the mean written by the
            action-conditioned critic.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_nested_cvar_critic
        >>> critic = make_nested_cvar_critic(8, in_features=3)
        >>> td = critic(TensorDict({"observation": torch.randn(5, 3)}, [5]))
        >>> td["state_value_quantiles"].shape, td["state_value"].shape
        (torch.Size([5, 8]), torch.Size([5, 1]))
        >>> q = make_nested_cvar_critic(8, in_features=3, num_actions=4)
        >>> td = TensorDict({"observation": torch.randn(5, 3), "action": torch.arange(5) % 4}, [5])
        >>> td = q(td)
        >>> td["state_value_quantiles"].shape, td["state_action_mean"].shape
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
    if num_actions is not None and action_dim is not None:
        raise ValueError(
            "pass num_actions (discrete actions) or action_dim (continuous), not both; got "
            f"num_actions={num_actions!r}, action_dim={action_dim!r}."
        )
    width = num_actions if num_actions is not None else action_dim
    if width is not None:
        name = "num_actions" if num_actions is not None else "action_dim"
        if isinstance(width, bool) or not isinstance(width, int) or width < 1:
            raise ValueError(f"{name} must be a positive int, got {name}={width!r}.")
        both = (in_features, None if in_features is None else in_features + width)
        value_net, atoms_net = (
            _mlp(n_in, n_out, num_cells, activation_class, last_layer_gain, device)
            for n_in, n_out in zip(both, (1, num_quantiles + 1))
        )
        return NestedCVaRQCritic(
            value_net,
            atoms_net,
            in_keys=in_keys,
            action_key=action_key,
            num_actions=num_actions,
            quantiles_key=quantiles_key,
            value_key=value_key,
            mean_key=mean_key,
        )
    mlp = _mlp(in_features, num_quantiles + 1, num_cells, activation_class, last_layer_gain, device)
    return TensorDictModule(
        nn.Sequential(mlp, _SplitHead(num_quantiles)),
        in_keys=in_keys,
        out_keys=[quantiles_key, value_key],
    )


# ------------------------------------------------------------------- risk-premium critic
class RiskPremiumCritic(TensorDictModuleBase):
    r"""A scalar critic ``V(x)`` and an action-conditioned termination-event head.

    ``value_net`` maps the observation to ``V(x)`` (``value_key``, ``[..., 1]``); it is the
    ordinary critic of the premium-adjusted reward ``r~ = r + kappa(x, a)``
    (:class:`~firl_torchrl.objectives.RiskPremiumGAE`). ``head_net`` maps the observation and
    the action (one-hot for ``num_actions`` discrete actions, as is for continuous ones) to three
    numbers about the one-step target ``y = r + gamma (1 - terminated) V(x')`` given ``(x, a)``:

    * ``event_logit_key``: the logit of ``p(event | x, a)`` (the event: a fall, a termination;
      trained by binary cross-entropy on the event flag),
    * ``y_other_key``: ``E[y | x, a, no event]`` (least squares on the samples without the event),
    * ``y_event_key``: ``E[y | x, a, event]`` (least squares on the event samples).

    The premium is the closed form :func:`~firl_torchrl.risk.premium.two_point_kappa` of these
    three: ``0`` where ``p`` is ``0`` or ``1``, so a deterministic move pays no premium whatever
    the jitter of ``y``. The logit's bias starts at ``event_logit_init`` (a prior ``p`` of
    ``sigmoid(-5) = 0.7%``). Built by :func:`make_risk_premium_critic`.

    Two TensorDict modules, each writing every key it declares:

    * the critic itself, ``V(x)``: ``in_keys`` the observation keys, ``out_keys``
      ``[value_key]`` (what PPO's critic loss and the bootstrap at the next state call);
    * :attr:`head`, a :class:`PremiumEventHead`: ``in_keys`` the observation keys and
      ``action_key``, ``out_keys`` :attr:`head_keys` (what the estimator and ``loss_premium``
      call), so each minibatch evaluates each network once. The losses and the estimator
      that read the head point its ``out_keys`` at their own keys on ``set_keys``
      (:meth:`set_head_keys`).

    The parameters are the critic's (``value_net.*``, ``head_net.*``): :attr:`head` holds none of
    its own.

    Raises (at call time):
        ValueError: an action whose width does not fit the head (``num_actions`` or
            ``action_dim``), or a discrete action outside ``[0, num_actions)``.
    """

    def __init__(
        self,
        value_net: nn.Module,
        head_net: nn.Module,
        *,
        in_keys: Sequence[NestedKey],
        action_key: NestedKey,
        num_actions: int | None,
        action_dim: int | None,
        value_key: NestedKey,
        event_logit_key: NestedKey = PREMIUM_EVENT_LOGIT,
        y_other_key: NestedKey = PREMIUM_Y_OTHER,
        y_event_key: NestedKey = PREMIUM_Y_EVENT,
    ) -> None:
        super().__init__()
        self.value_net, self.head_net = value_net, head_net
        self.obs_keys = list(in_keys)
        self.action_key, self.num_actions, self.action_dim = action_key, num_actions, action_dim
        self.in_keys = list(self.obs_keys)
        self.out_keys = [value_key]
        head = PremiumEventHead(self, [event_logit_key, y_other_key, y_event_key])
        object.__setattr__(self, "head", head)  # (not a child: the parameters stay head_net.*)

    @property
    def value_key(self) -> NestedKey:
        return self.out_keys[0]

    @property
    def head_keys(self) -> list[NestedKey]:
        """``[event_logit_key, y_other_key, y_event_key]``: the :attr:`head`'s ``out_keys``."""
        return list(self.head.out_keys)

    def set_head_keys(
        self,
        event_logit: NestedKey | None = None,
        y_other: NestedKey | None = None,
        y_event: NestedKey | None = None,
    ) -> None:
        """Point the :attr:`head`'s outputs at other keys (``None`` keeps one)."""
        new = (event_logit, y_other, y_event)
        self.head.out_keys = [k if n is None else n for k, n in zip(self.head.out_keys, new)]

    def _obs(self, tensordict: TensorDictBase) -> torch.Tensor:
        obs = [tensordict.get(k) for k in self.obs_keys]
        return obs[0] if len(obs) == 1 else torch.cat(obs, -1)

    def _action(self, action: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        if self.num_actions is not None:
            if not action.is_floating_point() and action.dtype != torch.bool:
                if action.shape[-1:] == (self.num_actions,) and action.shape[:-1] == obs.shape[:-1]:
                    return action.to(obs.dtype)  # integer one-hot
                if action.shape != obs.shape[:-1]:
                    raise ValueError(
                        f"the premium head takes a discrete action of shape {tuple(obs.shape[:-1])} "
                        f"(or one-hot [..., {self.num_actions}]), got {tuple(action.shape)}; "
                        "build it with make_risk_premium_critic(action_spec=env.action_spec)."
                    )
                if action.numel() and (action.min() < 0 or action.max() >= self.num_actions):
                    raise ValueError(
                        f"the premium head has num_actions={self.num_actions} but got actions in "
                        f"[{int(action.min())}, {int(action.max())}]; build it with "
                        "make_risk_premium_critic(action_spec=env.action_spec)."
                    )
                return nn.functional.one_hot(action.long(), self.num_actions).to(obs.dtype)
            action = action.to(obs.dtype)
            width = self.num_actions
        else:
            width = self.action_dim
        if action.shape[-1] != width:
            name = "num_actions" if self.num_actions is not None else "action_dim"
            raise ValueError(
                f"the premium head was built for {name}={width} but the action has width "
                f"{action.shape[-1]} (shape {tuple(action.shape)}); build it with "
                "make_risk_premium_critic(action_spec=env.action_spec)."
            )
        return action.to(obs.dtype)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write ``V(x)`` (``value_key``); the head is :attr:`head`."""
        tensordict.set(self.value_key, self.value_net(self._obs(tensordict)))
        return tensordict

    def target_copy(self, head: bool = False) -> RiskPremiumCritic:
        """A frozen copy for a target critic: ``V`` (and the head when ``head``), every
        parameter a copy with ``requires_grad=False``. Without the head, the copy's
        :attr:`head` raises; calling the copy writes ``V(x)`` as this critic does."""
        held = self.head_net
        self.head_net = None  # (not copied when the target has no head)
        try:
            target = copy.deepcopy(self)
        finally:
            self.head_net = held
        if head:
            target.head_net = copy.deepcopy(held)
        target.requires_grad_(False)
        return target


class PremiumEventHead(TensorDictModuleBase):
    """The event head of a :class:`RiskPremiumCritic` as a TensorDict module (its
    :attr:`~RiskPremiumCritic.head`): reads the observation and the action (``in_keys``) and
    writes the event logit, ``E[y | x, a, no event]`` and ``E[y | x, a, event]`` (``out_keys``,
    ``[..., 1]`` each). Its network is the critic's ``head_net``, run with whatever parameters
    the critic holds (functional ones included); it owns no parameters. (Its example:
    :func:`make_risk_premium_critic`.)
    """

    def __init__(self, critic: RiskPremiumCritic, out_keys: Sequence[NestedKey]) -> None:
        super().__init__()
        object.__setattr__(self, "_critic", critic)  # (not a child: no parameters of its own)
        self.in_keys = [*critic.obs_keys, critic.action_key]
        self.out_keys = list(out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        critic = self._critic
        if critic.head_net is None:
            raise RuntimeError(
                "this RiskPremiumCritic is a target copy without the event head "
                "(target_copy(head=False)); build the loss with target_head=True "
                "(method.loss.target_head=true) for a target head."
            )
        obs = critic._obs(tensordict)
        action = critic._action(tensordict.get(critic.action_key), obs)
        out = critic.head_net(torch.cat((obs, action), -1))
        for i, key in enumerate(self.out_keys):
            tensordict.set(key, out[..., i : i + 1])
        return tensordict


class RandomFourierFeatures(nn.Module):
    r"""Random Fourier features of the first ``in_features`` inputs, appended to the input.

    .. math::

        z \mapsto \big[\, z,\ \sin(z_{:d} B),\ \cos(z_{:d} B) \,\big],
        \qquad B \in \mathbb R^{d \times m},\ B_{ij} \sim \mathcal N(0, s^2),

    ``d = in_features``, ``m = num_features``, ``s = scale`` (per unit of the input). A
    network on these features resolves details of size about ``1 / s`` that an MLP on ``z``
    alone smooths over (the spectral bias; Tancik et al. 2020, "Fourier features let networks
    learn high frequency functions"; Rahimi & Recht 2007). ``B`` is a fixed buffer drawn from
    ``torch.Generator().manual_seed(seed)`` (saved in the ``state_dict``). Input ``[..., D]``
    with ``D >= d``; output ``[..., D + 2 m]``.

    Examples:
        >>> import torch
        >>> rff = RandomFourierFeatures(2, num_features=8, scale=4.0)
        >>> rff(torch.zeros(5, 3)).shape
        torch.Size([5, 19])
    """

    def __init__(self, in_features: int, num_features: int, scale: float, seed: int = 0) -> None:
        super().__init__()
        for name, v in (("in_features", in_features), ("num_features", num_features)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {name}={v!r}.")
        if not (float(scale) > 0.0) or float(scale) == float("inf"):
            raise ValueError(
                f"scale must be a positive number (frequencies per unit of input), got scale={scale!r}."
            )
        g = torch.Generator().manual_seed(int(seed))
        self.register_buffer("B", torch.randn(in_features, num_features, generator=g) * scale)
        self.in_features, self.num_features, self.scale = in_features, num_features, float(scale)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        proj = z[..., : self.in_features] @ self.B.to(z.dtype)
        return torch.cat((z, torch.sin(proj), torch.cos(proj)), -1)


class TwoPartEventHead(nn.Module):
    """The event head as two networks: ``classifier(z) -> [..., 1]`` (the event logit) and
    ``regressor(z) -> [..., 2]`` (``y_other``, ``y_event``); output ``[..., 3]`` in the
    :class:`RiskPremiumCritic` head's order. Separate weights keep the rare event's
    cross-entropy from sharing features with the least-squares fit of ``y`` (whose gradients
    are orders of magnitude larger)."""

    def __init__(self, classifier: nn.Module, regressor: nn.Module) -> None:
        super().__init__()
        self.classifier, self.regressor = classifier, regressor

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return torch.cat((self.classifier(z), self.regressor(z)), -1)


_ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "silu": nn.SiLU, "elu": nn.ELU}


def make_risk_premium_critic(
    *,
    in_features: int,
    action_spec: Any = None,
    num_actions: int | None = None,
    action_dim: int | None = None,
    in_keys: Sequence[NestedKey] = ("observation",),
    value_key: NestedKey = STATE_VALUE,
    action_key: NestedKey = "action",
    num_cells: Sequence[int] = (64, 64),
    activation_class: type[nn.Module] | Callable = nn.Tanh,
    last_layer_gain: float = 0.01,
    event_logit_init: float = -5.0,
    event_net: str = "shared",
    event_num_cells: Sequence[int] | None = None,
    event_activation: str | None = None,
    event_fourier_features: int = 0,
    event_fourier_scale: float = 1.0,
    seed: int = 0,
    device: torch.device | str | None = None,
) -> RiskPremiumCritic:
    """Build the :class:`RiskPremiumCritic`: a scalar ``V(x)`` and the event head at ``(x, a)``.

    The action's width comes from ``action_spec`` (a TorchRL spec: ``Categorical`` /
    ``OneHot`` give ``num_actions``, any other spec its last dimension as ``action_dim``), or
    from ``num_actions`` / ``action_dim`` directly (exactly one of the three).

    Keyword Args:
        in_features: observation width (the concatenated ``in_keys``).
        action_spec, num_actions, action_dim: the action the head reads (see above).
        num_cells, activation_class, last_layer_gain, device: ``V``'s MLP and the head's
            (TorchRL's PPO example initialisation).
        event_logit_init: initial bias of the event logit (prior ``p = sigmoid(init)``).
        event_net: ``"shared"`` (one MLP ``[obs, a] -> 3``) or ``"separate"`` (a
            :class:`TwoPartEventHead`: the classifier of ``p(event | x, a)`` has its own
            weights).
        event_num_cells, event_activation: the separate classifier's hidden sizes (default
            ``num_cells``) and activation (``"tanh"``, ``"relu"``, ``"silu"``, ``"elu"``;
            default ``activation_class``).
        event_fourier_features, event_fourier_scale: with ``m > 0`` features, the classifier
            reads :class:`RandomFourierFeatures` of the observation (``m`` sin/cos pairs at
            frequencies ``N(0, scale^2)`` per unit) besides ``[obs, a]``; needs
            ``event_net="separate"``.
        seed: seed of the Fourier frequencies.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_risk_premium_critic
        >>> critic = make_risk_premium_critic(in_features=3, num_actions=4)
        >>> td = TensorDict({"observation": torch.randn(5, 3), "action": torch.arange(5) % 4}, [5])
        >>> td = critic.head(critic(td))
        >>> td["state_value"].shape, td["premium", "event_logit"].shape
        (torch.Size([5, 1]), torch.Size([5, 1]))
        >>> critic.out_keys, critic.head.in_keys, critic.head.out_keys[0]
        (['state_value'], ['observation', 'action'], ('premium', 'event_logit'))
    """
    given = [x is not None for x in (action_spec, num_actions, action_dim)]
    if sum(given) != 1:
        raise ValueError(
            "pass exactly one of action_spec (the env's action spec), num_actions (discrete) "
            f"or action_dim (continuous); got action_spec={action_spec!r}, "
            f"num_actions={num_actions!r}, action_dim={action_dim!r}."
        )
    if action_spec is not None:
        n = getattr(action_spec, "n", None)
        if n is not None and not action_spec.dtype.is_floating_point:
            num_actions = (
                int(n) if action_spec.__class__.__name__ != "OneHot" else int(action_spec.shape[-1])
            )
        else:
            if len(action_spec.shape) == 0:
                raise ValueError(
                    f"action_spec {action_spec!r} has no action dimension; pass num_actions or "
                    "action_dim."
                )
            action_dim = int(action_spec.shape[-1])
    width = num_actions if num_actions is not None else action_dim
    name = "num_actions" if num_actions is not None else "action_dim"
    if isinstance(width, bool) or not isinstance(width, int) or width < 1:
        raise ValueError(f"{name} must be a positive int, got {name}={width!r}.")
    if isinstance(in_features, bool) or not isinstance(in_features, int) or in_features < 1:
        raise ValueError(f"in_features must be a positive int, got in_features={in_features!r}.")
    if event_net not in ("shared", "separate"):
        raise ValueError(f"event_net must be 'shared' or 'separate', got event_net={event_net!r}.")
    m = event_fourier_features
    if isinstance(m, bool) or not isinstance(m, int) or m < 0:
        raise ValueError(
            f"event_fourier_features must be an int >= 0, got event_fourier_features={m!r}."
        )
    if m and event_net != "separate":
        raise ValueError(
            f"event_fourier_features={m} needs event_net='separate' (the Fourier features feed "
            "the classifier only); set event_net='separate' or event_fourier_features=0."
        )
    if event_activation is not None and event_activation not in _ACTIVATIONS:
        raise ValueError(
            f"event_activation must be one of {sorted(_ACTIVATIONS)} or None, got "
            f"event_activation={event_activation!r}."
        )
    in_keys = [in_keys] if isinstance(in_keys, str) else list(in_keys)
    value_net = _mlp(in_features, 1, num_cells, activation_class, last_layer_gain, device)
    if event_net == "shared":
        head_net = _mlp(
            in_features + width, 3, num_cells, activation_class, last_layer_gain, device
        )
        with torch.no_grad():
            head_net[-1].bias[0] = float(event_logit_init)
    else:
        act = _ACTIVATIONS[event_activation] if event_activation else activation_class
        cells = list(num_cells if event_num_cells is None else event_num_cells)
        clf = _mlp(in_features + width + 2 * m, 1, cells, act, last_layer_gain, device)
        with torch.no_grad():
            clf[-1].bias[0] = float(event_logit_init)
        if m:
            rff = RandomFourierFeatures(in_features, m, event_fourier_scale, seed)
            clf = nn.Sequential(rff.to(device), clf)
        reg = _mlp(in_features + width, 2, num_cells, activation_class, last_layer_gain, device)
        head_net = TwoPartEventHead(clf, reg)
    return RiskPremiumCritic(
        value_net,
        head_net,
        in_keys=in_keys,
        action_key=action_key,
        num_actions=num_actions,
        action_dim=action_dim,
        value_key=value_key,
    )
