"""CVaRGAE: generalized advantage estimation on CVaR values of a return-distribution critic.

Not the nested CVaR: that is :class:`~firl_torchrl.objectives.NestedCVaR` (the default of the
risk losses). CVaRGAE is the explicit ``critic_target="return"`` option, what rsl_rl's DPPO
does. The critic ``Z_phi(x)`` predicts ``K`` quantiles of the (discounted) **return** distribution.
Its risk value is ``V_alpha(x) = CVaR_alpha(Z_phi(x))`` with ``tail="lower"`` by default:
TorchRL trains on rewards, so the worst outcomes are the *small* returns (the upper tail of a
cost is the lower tail of a return; :func:`firl_torchrl.risk.cvar` owns that convention).
"""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import asdict, dataclass
from enum import Enum
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey, unravel_key
from torchrl.objectives.utils import hold_out_net, register_value_estimator
from torchrl.objectives.value import ValueEstimatorBase
from torchrl.objectives.value.functional import (
    generalized_advantage_estimate,
    vec_generalized_advantage_estimate,
)

from firl_torchrl._compat import self_set_grad_enabled, self_set_skip_existing
from firl_torchrl.keys import STATE_VALUE_QUANTILES, VALUE_TARGET_QUANTILES
from firl_torchrl.risk.cvar import Tail, check_alpha, cvar
from firl_torchrl.risk.quantile import distributional_td_target

__all__ = ["CVaRGAE", "RiskValueEstimators"]

QuantileTarget = Literal["td0", "lambda_shift"]


class RiskValueEstimators(Enum):
    """Value estimators added by firl-torchrl to TorchRL's registry.

    Usable wherever TorchRL takes a :class:`~torchrl.objectives.utils.ValueEstimators`
    member, or by its lowercase name: ``loss.make_value_estimator("cvargae", alpha=0.1)``.
    """

    CVaRGAE = "GAE on CVaR values of a quantile critic, with distributional targets"
    NestedCVaR = "one-step nested CVaR: scalar bootstrap, tail atoms, Rockafellar-Uryasev advantage"
    PremiumGAE = "GAE(lambda) on the risk-premium reward r + kappa(x, a) (nested CVaR)"


def _next(key: NestedKey) -> tuple[str, ...]:
    key = unravel_key(key)
    return ("next", key) if isinstance(key, str) else ("next", *key)


def _check_tail(tail: str) -> str:
    if tail not in ("upper", "lower"):
        raise ValueError(
            f"tail must be 'lower' (returns/rewards: worst = small) or 'upper' "
            f"(costs: worst = large), got tail={tail!r}."
        )
    return tail


class _RiskEstimator(ValueEstimatorBase):
    """What the two risk estimators share: their keys (TorchRL's plus the quantile keys),
    ``for_loss`` (the loss's ``alpha``/``tail``), ``in_keys``/``out_keys`` and ``set_keys``."""

    @dataclass
    class _AcceptedKeys(ValueEstimatorBase._AcceptedKeys):
        """TorchRL's estimator keys plus the two quantile keys.

        Attributes:
            value_quantiles: the critic's atoms ``[..., K]`` (read). Defaults to
                ``"state_value_quantiles"``.
            value_target_quantiles: the critic's quantile targets (written). Defaults to
                ``"value_target_quantiles"``.
        """

        value_quantiles: NestedKey = STATE_VALUE_QUANTILES
        value_target_quantiles: NestedKey = VALUE_TARGET_QUANTILES

    default_keys = _AcceptedKeys

    def _network_free_keys(self) -> list:
        """The critic outputs read from the input when there is no ``value_network``."""
        return [self.tensor_keys.value_quantiles]

    @classmethod
    def for_loss(cls, loss_module, **hyperparams):
        """Build against ``loss_module``: its ``critic_network`` and, if it has them, its
        ``alpha`` and ``tail`` (explicit ``hyperparams`` win)."""
        for name in ("alpha", "tail"):
            if name not in hyperparams and hasattr(loss_module, name):
                hyperparams[name] = getattr(loss_module, name)
        return super().for_loss(loss_module, **hyperparams)

    @property
    def in_keys(self):
        try:
            net_in = list(self.value_network.in_keys)
        except AttributeError:
            net_in = self._network_free_keys()
        return (
            net_in
            + [
                ("next", self.tensor_keys.reward),
                ("next", self.tensor_keys.done),
                ("next", self.tensor_keys.terminated),
            ]
            + [_next(k) for k in net_in]
        )

    @property
    def out_keys(self):
        return [
            self.tensor_keys.advantage,
            self.tensor_keys.value_target,
            self.tensor_keys.value_target_quantiles,
        ]

    def set_keys(self, **kwargs) -> None:
        """Set tensordict key names (TorchRL's rules; ``value`` is an output here).

        Raises:
            KeyError: for a name that is not an accepted key (TorchRL's estimator
                convention), or a ``value_quantiles`` key the critic does not write.
            ValueError: for a key value that is not a NestedKey.
        """
        for key, value in list(kwargs.items()):
            if key not in self._AcceptedKeys.__dataclass_fields__:
                raise KeyError(
                    f"{key} is not an accepted tensordict key for {type(self).__name__}; accepted: "
                    f"{sorted(self._AcceptedKeys.__dataclass_fields__)}."
                )
            if value is None or not isinstance(value, (str, tuple)):
                raise ValueError(
                    f"key {key} must be a NestedKey (str or tuple of str), got {value!r}."
                )
            value = unravel_key(value)
            if (
                key == "value_quantiles"
                and hasattr(self.value_network, "out_keys")
                and value not in [unravel_key(k) for k in self.value_network.out_keys]
            ):
                raise KeyError(
                    f"value_quantiles key {value!r} is not written by the critic "
                    f"(out_keys={self.value_network.out_keys})."
                )
            kwargs[key] = value
        conf = (
            asdict(self.default_keys()) if self._tensor_keys is None else asdict(self._tensor_keys)
        )
        conf.update(kwargs)
        self._tensor_keys = self._AcceptedKeys(**conf)

    def value_estimate(
        self,
        tensordict,
        params: TensorDictBase | None = None,
        target_params: TensorDictBase | None = None,
        time_dim: int | None = None,
        **kwargs,
    ) -> torch.Tensor:
        """The scalar ``value_target`` the estimator writes (CVaRGAE: the CVaR lambda-return;
        NestedCVaR: the Rockafellar-Uryasev target), without touching the input."""
        out = self.forward(
            tensordict.copy(), params=params, target_params=target_params, time_dim=time_dim
        )
        return out.get(self.tensor_keys.value_target)


@register_value_estimator(
    RiskValueEstimators.CVaRGAE,
    default_kwargs={"gamma": 0.99, "lmbda": 0.95, "differentiable": True},
)
class CVaRGAE(_RiskEstimator):
    r"""GAE computed from the CVaR of a quantile critic, plus the critic's quantile targets.

    With ``V_alpha(x) = CVaR_alpha(Z(x))`` (``tail="lower"``: the mean of the worst
    ``alpha``-fraction of the return distribution; ``alpha=1`` is the mean):

    .. math::

        \delta_t = r_t + \gamma (1 - \mathrm{terminated}_t) V_\alpha(x_{t+1}) - V_\alpha(x_t),
        \qquad A_t = \sum_{l \ge 0} (\gamma\lambda)^l
            \Big[\prod_{m<l} (1 - \mathrm{done}_{t+m})\Big] \delta_{t+l},

    computed by TorchRL's own
    :func:`~torchrl.objectives.value.functional.vec_generalized_advantage_estimate`
    (``done`` cuts the recursion, ``terminated`` kills the bootstrap: a truncated step
    bootstraps on ``Z(x_{t+1})`` of the stored final observation, a terminal one does not).
    ``value_target = A + V_alpha`` is the CVaR lambda-return.

    **What it optimises: neither nested nor static CVaR.** Only the bootstrapped values
    carry risk; the realised rewards inside a lambda-return are risk-neutral samples. In
    expectation, one step of the advantage scores an action by ``(1 - lambda) * CVaR_alpha +
    lambda * mean`` of the next state's return distribution (see
    ``tests/test_objectives.py``), and even at ``lmbda=0`` the sampled ``x_{t+1}`` makes the
    advantage the *mean* over this step's own randomness (the CVaR enters only from the next
    state on): not the nested CVaR of DESIGN.md. On issue 9's three-state example (risky:
    5% slip, else +10; safe: +8) this estimator picks risky at ``alpha=0.1`` (measured:
    every seed, ``lmbda`` 0 and 0.95) where the nested optimum is safe. The atom-wise target
    also drops a tail lighter than the lowest level ``1/(2K)`` at every backup.
    ``lmbda -> 1`` is risk-neutral Monte-Carlo.

    **Critic targets** (written to ``"value_target_quantiles"``, ``[..., K]``):

    * ``target="td0"`` (default): the distributional Bellman target, atom by atom,
      ``y_i = r + gamma * (1 - terminated) * Z_i(x')`` with ``Z`` from ``target_params``
      when given (a target network) and detached. It is the default because it is the
      only one of the two that *learns the shape* of the distribution, which is what
      CVaR reads: the spread of ``y`` across transitions carries the randomness of the
      reward and of the next state.
    * ``target="lambda_shift"``: ``y_i = Z_i(x) + (G^lambda_t - V_alpha(x))``, every atom
      shifted by the scalar CVaR lambda-return error. It moves the location faster (lower
      bias) but regresses the atoms onto a copy of their own shape, so the spread of the
      distribution is never learned from data; use it only with a critic whose shape is
      learned elsewhere, or for ablations.

    Args:
        (all keyword-only)
        gamma: discount.
        lmbda: GAE lambda.
        value_network: the quantile critic (writes ``"state_value_quantiles"``). ``None``:
            read ``"state_value_quantiles"`` and ``("next", "state_value_quantiles")`` from
            the input.
        alpha: CVaR level in ``(0, 1]``. Defaults to ``0.1``.
        tail: ``"lower"`` (default, returns) or ``"upper"`` (a critic of costs).
        target: ``"td0"`` (default) or ``"lambda_shift"``, see above.
        average_gae: standardise the advantage (after the targets are built).
        differentiable: propagate gradients through the estimate (TorchRL's meaning).
        vectorized: use the vectorised GAE kernel.
        skip_existing: TorchRL's ``skip_existing`` for the critic call.
        device: device of the ``gamma``/``lmbda`` buffers.
        time_dim: the time dimension of the input (default: the one named ``"time"``,
            else the last).
        deactivate_vmap: call the critic twice instead of under ``vmap``.

    Keys (``set_keys``): the TorchRL ones (``advantage``, ``value_target``, ``value`` --
    here the *output* CVaR value ``V_alpha(x)`` ``[..., 1]`` --, ``reward``, ``done``,
    ``terminated``, ...) plus ``value_quantiles`` (``"state_value_quantiles"``, read) and
    ``value_target_quantiles`` (``"value_target_quantiles"``, written).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_quantile_critic
        >>> from firl_torchrl.objectives import CVaRGAE
        >>> critic = make_quantile_critic(8, in_features=3)
        >>> gae = CVaRGAE(gamma=0.99, lmbda=0.5, value_network=critic, alpha=0.25)
        >>> B, T = 4, 5
        >>> td = TensorDict(
        ...     {
        ...         "observation": torch.randn(B, T, 3),
        ...         "next": {
        ...             "observation": torch.randn(B, T, 3),
        ...             "reward": torch.randn(B, T, 1),
        ...             "done": torch.zeros(B, T, 1, dtype=torch.bool),
        ...             "terminated": torch.zeros(B, T, 1, dtype=torch.bool),
        ...         },
        ...     },
        ...     [B, T],
        ... )
        >>> td = gae(td)
        >>> td["advantage"].shape, td["value_target_quantiles"].shape, td["state_value"].shape
        (torch.Size([4, 5, 1]), torch.Size([4, 5, 8]), torch.Size([4, 5, 1]))
    """

    def __init__(
        self,
        *,
        gamma: float | torch.Tensor,
        lmbda: float | torch.Tensor,
        value_network: TensorDictModule | None,
        alpha: float = 0.1,
        tail: Tail = "lower",
        target: QuantileTarget = "td0",
        average_gae: bool = False,
        differentiable: bool = False,
        vectorized: bool = True,
        skip_existing: bool | None = None,
        device: torch.device | None = None,
        time_dim: int | None = None,
        deactivate_vmap: bool = False,
    ):
        super().__init__(
            value_network=value_network,
            differentiable=differentiable,
            skip_existing=skip_existing,
            device=device,
            deactivate_vmap=deactivate_vmap,
        )
        self.alpha = check_alpha(alpha)
        self.tail = _check_tail(tail)
        if target not in ("td0", "lambda_shift"):
            raise ValueError(f"target must be 'td0' or 'lambda_shift', got target={target!r}.")
        self.target = target
        for name, val in (("gamma", gamma), ("lmbda", lmbda)):
            t = torch.as_tensor(val, dtype=torch.get_default_dtype(), device=self._device)
            if t.numel() != 1 or not (0.0 <= float(t) <= 1.0):
                raise ValueError(f"{name} must be a scalar in [0, 1], got {name}={val!r}.")
            self.register_buffer(name, t.clone())
        self.average_gae = average_gae
        self.vectorized = vectorized
        self.time_dim = time_dim

    def _risk_value(self, quantiles: torch.Tensor) -> torch.Tensor:
        return cvar(quantiles, self.alpha, tail=self.tail, dim=-1).unsqueeze(-1)

    def _get_quantiles(self, tensordict, params, target_params):
        keys = self.tensor_keys
        if self.value_network is not None:
            if params is not None:
                params = params.detach()
                if target_params is None:
                    target_params = params.clone(False)
            ctx = (
                hold_out_net(self.value_network)
                if (params is None and target_params is None)
                else nullcontext()
            )
            with ctx:
                quantiles, next_quantiles, _ = self._call_value_nets(
                    data=tensordict,
                    params=params,
                    next_params=target_params,
                    single_call=False,
                    value_key=keys.value_quantiles,
                    detach_next=True,
                    vmap_randomness=self.vmap_randomness,
                )
            return quantiles, next_quantiles
        quantiles = tensordict.get(keys.value_quantiles, None)
        next_key = _next(keys.value_quantiles)
        next_quantiles = tensordict.get(next_key, None)
        missing = [
            k
            for k, v in ((keys.value_quantiles, quantiles), (next_key, next_quantiles))
            if v is None
        ]
        if missing:
            raise KeyError(
                f"CVaRGAE has no value_network and the input lacks {missing}: pass the "
                "quantile critic as value_network or write its atoms under these keys."
            )
        return quantiles, next_quantiles.detach()

    @self_set_skip_existing
    @self_set_grad_enabled
    @dispatch
    def forward(
        self,
        tensordict: TensorDictBase,
        *,
        params: TensorDictBase | None = None,
        target_params: TensorDictBase | None = None,
        time_dim: int | None = None,
    ) -> TensorDictBase:
        """Write the CVaR advantage, the CVaR lambda-return, ``V_alpha`` and the quantile targets.

        Args:
            tensordict: ``[*B, T]`` data with the critic's inputs at the root and under
                ``"next"``, and ``("next", "reward")``, ``("next", "done")``,
                ``("next", "terminated")`` (``terminated`` defaults to ``done``).

        Keyword Args:
            params: functional critic parameters for ``Z(x)`` (detached here).
            target_params: parameters for ``Z(x')`` (a target network); default ``params``.
            time_dim: overrides the time dimension.

        Returns:
            the input, updated in place.
        """
        if tensordict.batch_dims < 1:
            raise RuntimeError(
                "CVaRGAE expects a [*B, T] tensordict with a time dimension, got "
                f"batch_size={tuple(tensordict.batch_size)}."
            )
        keys = self.tensor_keys
        reward = tensordict.get(("next", keys.reward), None)
        done = tensordict.get(("next", keys.done), None)
        missing = [("next", k) for k, v in ((keys.reward, reward), (keys.done, done)) if v is None]
        if missing:
            raise KeyError(f"CVaRGAE needs {missing} in the input tensordict.")
        terminated = tensordict.get(("next", keys.terminated), default=done)
        device = reward.device
        if self.gamma.device != device:
            self.gamma = self.gamma.to(device)
            self.lmbda = self.lmbda.to(device)
        gamma, lmbda = self.gamma, self.lmbda
        steps_to_next_obs = tensordict.get(keys.steps_to_next_obs, None)
        if steps_to_next_obs is not None:
            gamma = gamma ** steps_to_next_obs.view_as(reward)

        quantiles, next_quantiles = self._get_quantiles(tensordict, params, target_params)
        if quantiles.shape[:-1] != reward.shape[:-1]:
            raise RuntimeError(
                f"critic atoms {tuple(quantiles.shape)} do not match the reward "
                f"{tuple(reward.shape)}: expected [*B, T, K] against [*B, T, 1]."
            )
        value = self._risk_value(quantiles)
        next_value = self._risk_value(next_quantiles)
        time_dim = self._get_time_dim(time_dim, tensordict)
        # TorchRL 0.15's vectorised kernel fails for gamma * lmbda == 0 (an empty geometric
        # series); the loop kernel is exact there and costs nothing extra.
        vectorized = self.vectorized and bool((self.gamma * self.lmbda) != 0)
        gae = vec_generalized_advantage_estimate if vectorized else generalized_advantage_estimate
        adv, value_target = gae(
            gamma,
            lmbda,
            value,
            next_value,
            reward,
            done=done,
            terminated=terminated,
            time_dim=time_dim,
        )
        if self.target == "td0":
            target = distributional_td_target(reward, next_quantiles.detach(), gamma, terminated)
        else:
            target = quantiles.detach() + (value_target - value).detach()
        if self.average_gae:
            adv = (adv - adv.mean()) / adv.std().clamp_min(1e-4)
        tensordict.set(keys.advantage, adv)
        tensordict.set(keys.value_target, value_target)
        tensordict.set(keys.value, value)
        tensordict.set(keys.value_target_quantiles, target)
        return tensordict
