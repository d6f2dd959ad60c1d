r"""The value estimators of firl-torchrl, on one base class (:class:`RiskEstimatorBase`).

* :class:`NestedCVaR`: the one-step nested-CVaR actor-critic's estimator (the default of the
  risk losses; its mathematics: :mod:`firl_torchrl.objectives.nested`);
* :class:`CVaRGAE`: GAE on CVaR values of a return-distribution critic (rsl_rl's DPPO; the
  explicit ``critic_target="return"`` option);
* :class:`RiskPremiumGAE`: GAE(lambda) on the premium-adjusted reward ``r + kappa(x, a)``
  (the risk-premium learner, :mod:`firl_torchrl.objectives.premium`).

All three are registered in TorchRL's value-estimator registry
(:class:`RiskValueEstimators`). TorchRL trains on rewards, so the worst outcomes are the
*small* returns (the upper tail of a cost is the lower tail of a return;
:func:`firl_torchrl.risk.cvar` owns that convention).

CVaRGAE is not the nested CVaR. Its critic ``Z_phi(x)`` predicts ``K`` quantiles of the
(discounted) **return** distribution; its risk value is ``V_alpha(x) = CVaR_alpha(Z_phi(x))``
with ``tail="lower"`` by default.
"""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import asdict, dataclass
from enum import Enum
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey, unravel_key
from torchrl.objectives.utils import hold_out_net, register_value_estimator
from torchrl.objectives.value import ValueEstimatorBase
from torchrl.objectives.value.functional import (
    generalized_advantage_estimate,
    vec_generalized_advantage_estimate,
)

from firl_torchrl import keys as _keys
from firl_torchrl._compat import self_set_grad_enabled, self_set_skip_existing
from firl_torchrl.keys import (
    PREMIUM_EVENT_LOGIT,
    PREMIUM_KAPPA,
    PREMIUM_TARGET,
    PREMIUM_Y_EVENT,
    PREMIUM_Y_OTHER,
    STATE_VALUE_QUANTILES,
    VALUE_TARGET_QUANTILES,
)
from firl_torchrl.objectives.nested import nested_cvar_advantage
from firl_torchrl.risk.cvar import Tail, check_alpha, cvar
from firl_torchrl.risk.premium import two_point_kappa
from firl_torchrl.risk.quantile import distributional_td_target

__all__ = [
    "CVaRGAE",
    "NestedCVaR",
    "RiskEstimatorBase",
    "RiskPremiumGAE",
    "RiskValueEstimators",
]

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


class RiskEstimatorBase(ValueEstimatorBase):
    """What the risk value estimators share (:class:`CVaRGAE`, :class:`NestedCVaR`,
    :class:`RiskPremiumGAE`): ``for_loss`` (the loss's risk attributes), the discount
    buffers, the step inputs (``reward``, ``done``, ``terminated`` under ``"next"``, the
    discount per step), the GAE kernel choice, the critic called with functional parameters,
    the advantage standardisation and ``value_estimate``."""

    #: the loss attributes :meth:`for_loss` passes on unless the call names them
    _FROM_LOSS: tuple[str, ...] = ("alpha", "tail")

    @classmethod
    def for_loss(cls, loss_module, **hyperparams):
        """Build against ``loss_module``: its ``critic_network`` and, if it has them, its
        risk attributes (``alpha``, and ``tail`` where the estimator takes one; explicit
        ``hyperparams`` win)."""
        for name in cls._FROM_LOSS:
            if name not in hyperparams and hasattr(loss_module, name):
                hyperparams[name] = getattr(loss_module, name)
        return super().for_loss(loss_module, **hyperparams)

    def _register_unit(self, name: str, value: float | torch.Tensor) -> None:
        """Register ``value`` (``gamma``, ``lmbda``) as a scalar buffer in ``[0, 1]``."""
        t = torch.as_tensor(value, dtype=torch.get_default_dtype(), device=self._device)
        if t.numel() != 1 or not bool(torch.isfinite(t)) or not (0.0 <= float(t) <= 1.0):
            raise ValueError(
                f"{name} must be a scalar in [0, 1], got {name}={value!r}"
                + (
                    " (lmbda=0: one-step TD, lmbda=1: Monte-Carlo; e.g. lmbda=0.95)."
                    if name == "lmbda"
                    else "."
                )
            )
        self.register_buffer(name, t.clone())
        # the host value, read once here: the GAE kernel's choice needs it every call
        self._units = {**getattr(self, "_units", {}), name: float(t)}

    def _load_from_state_dict(self, *args, **kwargs) -> None:
        super()._load_from_state_dict(*args, **kwargs)
        for name in getattr(self, "_units", {}):  # a loaded gamma / lmbda: its host value
            self._units[name] = float(getattr(self, name))

    def _check_time_dim(self, tensordict: TensorDictBase) -> None:
        if tensordict.batch_dims < 1:
            raise RuntimeError(
                f"{type(self).__name__} expects a [*B, T] tensordict with a time dimension, "
                f"got batch_size={tuple(tensordict.batch_size)}."
            )

    def _step_inputs(self, tensordict: TensorDictBase):
        """``(reward, done, terminated, gamma)`` of the transitions: ``terminated`` defaults
        to ``done``, the discount buffers follow the reward's device, and ``gamma`` is raised
        to ``steps_to_next_obs`` where the input has it.

        Raises:
            KeyError: ``("next", reward)`` or ``("next", done)`` is missing.
        """
        keys = self.tensor_keys
        reward = tensordict.get(_next(keys.reward), None)
        done = tensordict.get(_next(keys.done), None)
        missing = [_next(k) for k, v in ((keys.reward, reward), (keys.done, done)) if v is None]
        if missing:
            raise KeyError(f"{type(self).__name__} needs {missing} in the input tensordict.")
        terminated = tensordict.get(_next(keys.terminated), default=done)
        if self.gamma.device != reward.device:
            self.gamma = self.gamma.to(reward.device)
            if hasattr(self, "lmbda"):
                self.lmbda = self.lmbda.to(reward.device)
        gamma = self.gamma
        steps_to_next_obs = tensordict.get(keys.steps_to_next_obs, None)
        if steps_to_next_obs is not None:
            gamma = gamma ** steps_to_next_obs.view_as(reward)
        return reward, done, terminated, gamma

    def _gae(self, gamma, value, next_value, reward, done, terminated, time_dim):
        """TorchRL's GAE(lambda): ``(advantage, value_target)``."""
        # TorchRL 0.15's vectorised kernel fails for gamma * lmbda == 0 (an empty geometric
        # series); the loop kernel is exact there and costs nothing extra. (gamma and lmbda
        # as registered: no read of the buffers on the host per call.)
        vectorized = self.vectorized and self._units["gamma"] * self._units["lmbda"] != 0
        gae = vec_generalized_advantage_estimate if vectorized else generalized_advantage_estimate
        return gae(
            gamma,
            self.lmbda,
            value,
            next_value,
            reward,
            done=done,
            terminated=terminated,
            time_dim=time_dim,
        )

    def _standardised(self, adv: torch.Tensor) -> torch.Tensor:
        """``adv`` standardised over the batch when ``average_gae`` (TorchRL's name)."""
        if self.average_gae:
            return (adv - adv.mean()) / adv.std().clamp_min(1e-4)
        return adv

    @staticmethod
    def _call_net(net, td: TensorDictBase, params, method: str = "forward") -> TensorDictBase:
        """``net.<method>(td)``, with the functional ``params`` in the module when given."""
        ctx = (
            params.to_module(net, preserve_module_state=False)
            if params is not None
            else nullcontext()
        )
        with ctx:
            return getattr(net, method)(td)

    def value_estimate(
        self,
        tensordict,
        params: TensorDictBase | None = None,
        target_params: TensorDictBase | None = None,
        time_dim: int | None = None,
        **kwargs,
    ) -> torch.Tensor:
        """The scalar ``value_target`` the estimator writes (CVaRGAE: the CVaR lambda-return;
        NestedCVaR: the Rockafellar-Uryasev target; RiskPremiumGAE: the lambda-return of
        ``r + kappa``), without touching the input."""
        out = self.forward(
            tensordict.copy(), params=params, target_params=target_params, time_dim=time_dim
        )
        return out.get(self.tensor_keys.value_target)


class _QuantileEstimator(RiskEstimatorBase):
    """The keys of the two quantile-critic estimators (:class:`CVaRGAE`, :class:`NestedCVaR`):
    TorchRL's plus the quantile keys, ``in_keys``/``out_keys`` and ``set_keys``."""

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


@register_value_estimator(
    RiskValueEstimators.CVaRGAE,
    default_kwargs={"gamma": 0.99, "lmbda": 0.95, "differentiable": True},
)
class CVaRGAE(_QuantileEstimator):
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
    state on): not the nested CVaR of DESIGN.md. On the three-state example
    (:func:`~firl_torchrl.exact.three_state_example`: risky, 5% slip, else +10; safe: +8)
    this estimator prefers risky at ``alpha=0.1`` where the nested optimum is safe
    (docs/notes/2026-12-23_house.md). The atom-wise target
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
        self._register_unit("gamma", gamma)
        self._register_unit("lmbda", lmbda)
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
        self._check_time_dim(tensordict)
        keys = self.tensor_keys
        reward, done, terminated, gamma = self._step_inputs(tensordict)
        quantiles, next_quantiles = self._get_quantiles(tensordict, params, target_params)
        if quantiles.shape[:-1] != reward.shape[:-1]:
            raise RuntimeError(
                f"critic atoms {tuple(quantiles.shape)} do not match the reward "
                f"{tuple(reward.shape)}: expected [*B, T, K] against [*B, T, 1]."
            )
        value = self._risk_value(quantiles)
        next_value = self._risk_value(next_quantiles)
        time_dim = self._get_time_dim(time_dim, tensordict)
        adv, value_target = self._gae(gamma, value, next_value, reward, done, terminated, time_dim)
        if self.target == "td0":
            target = distributional_td_target(reward, next_quantiles.detach(), gamma, terminated)
        else:
            target = quantiles.detach() + (value_target - value).detach()
        adv = self._standardised(adv)
        tensordict.set(keys.advantage, adv)
        tensordict.set(keys.value_target, value_target)
        tensordict.set(keys.value, value)
        tensordict.set(keys.value_target_quantiles, target)
        return tensordict


@register_value_estimator(RiskValueEstimators.NestedCVaR, default_kwargs={"gamma": 0.99})
class NestedCVaR(_QuantileEstimator):
    r"""Value estimator of the nested-CVaR actor-critic (see the module docstring).

    Reads the nested critic's ``V_alpha(x)`` (``value``, ``"state_value"`` ``[..., 1]``) and
    tail atoms (``value_quantiles`` ``[..., K]``, the last one read as ``VaR_alpha``) at
    ``x_t``, and ``V_alpha(x_{t+1})`` (from ``target_params`` when given: a target network),
    and writes

    * ``value_target_quantiles`` ``[..., 1]``: the one-step target ``y_t`` (one sample; the
      atoms regress onto it by the quantile loss at the tail levels),
    * ``value_target`` ``[..., 1]``: the Rockafellar-Uryasev target ``g_t`` (the ``V_alpha``
      head regresses onto it by least squares),
    * ``advantage`` ``[..., 1]``: ``A_t = g_t - V_alpha(x_t)``.

    With an action-conditioned critic (:class:`~firl_torchrl.modules.NestedCVaRQCritic`,
    which also writes the mean ``m(x_t, a_t)`` of ``y`` given the action) the VaR atom is
    read at ``(x_t, a_t)`` and clipped at ``m``: ``q = min(q_alpha(x_t, a_t), m(x_t, a_t))``.

    Everything is computed without gradients (targets and advantages are constants for the
    losses). Truncated steps bootstrap on the stored final observation, terminated ones do
    not. No time dimension is needed: each transition is scored on its own, so the input may
    be ``[*B, T]`` or a flat ``[N]`` batch of transitions (a replay buffer's sample).

    Args:
        (all keyword-only)
        gamma: discount in ``[0, 1]``.
        value_network: the nested critic (:func:`~firl_torchrl.modules.make_nested_cvar_critic`).
            ``None``: read ``value``, ``value_quantiles`` and ``("next", value)`` from the input.
        alpha: CVaR level in ``(0, 1]``. Defaults to ``0.1``.
        tail: ``"lower"`` (default, returns) or ``"upper"`` (a critic of costs).
        average_gae: standardise the advantage (TorchRL's name).
        skip_existing, device, deactivate_vmap: TorchRL's.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_nested_cvar_critic
        >>> from firl_torchrl.objectives import NestedCVaR
        >>> critic = make_nested_cvar_critic(8, in_features=3)
        >>> est = NestedCVaR(gamma=0.99, value_network=critic, alpha=0.1)
        >>> td = TensorDict(
        ...     {
        ...         "observation": torch.randn(4, 5, 3),
        ...         "next": {
        ...             "observation": torch.randn(4, 5, 3),
        ...             "reward": torch.randn(4, 5, 1),
        ...             "done": torch.zeros(4, 5, 1, dtype=torch.bool),
        ...             "terminated": torch.zeros(4, 5, 1, dtype=torch.bool),
        ...         },
        ...     },
        ...     [4, 5],
        ... )
        >>> td = est(td)
        >>> td["advantage"].shape, td["value_target"].shape, td["value_target_quantiles"].shape
        (torch.Size([4, 5, 1]), torch.Size([4, 5, 1]), torch.Size([4, 5, 1]))
    """

    def __init__(
        self,
        *,
        gamma: float | torch.Tensor,
        value_network: TensorDictModule | None,
        alpha: float = 0.1,
        tail: Tail = "lower",
        average_gae: bool = False,
        skip_existing: bool | None = None,
        device: torch.device | None = None,
        deactivate_vmap: bool = False,
    ):
        super().__init__(
            value_network=value_network,
            differentiable=False,
            skip_existing=skip_existing,
            device=device,
            deactivate_vmap=deactivate_vmap,
        )
        self.alpha = check_alpha(alpha)
        self.tail = _check_tail(tail)
        self._register_unit("gamma", gamma)
        self.average_gae = average_gae

    def _network_free_keys(self) -> list:
        return [self.tensor_keys.value, self.tensor_keys.value_quantiles]

    def _critic(self, td: TensorDictBase, params) -> TensorDictBase:
        net = self.value_network
        return self._call_net(net, td.select(*net.in_keys, strict=False), params)

    def _values(self, tensordict, params, target_params):
        keys = self.tensor_keys
        if self.value_network is None:
            got = {
                k: tensordict.get(k, None)
                for k in (keys.value, keys.value_quantiles, _next(keys.value))
            }
            missing = [k for k, v in got.items() if v is None]
            if missing:
                raise KeyError(
                    f"NestedCVaR has no value_network and the input lacks {missing}: pass the "
                    "nested critic (make_nested_cvar_critic) as value_network or write "
                    "V_alpha and its tail atoms under these keys."
                )
            return got[keys.value], got[keys.value_quantiles], got[_next(keys.value)], None
        if params is not None:
            params = params.detach()
            if target_params is None:
                target_params = params
        cur = self._critic(tensordict, params)
        nxt = self._critic(tensordict.get("next"), target_params)
        out = []
        for src, key in ((cur, keys.value), (cur, keys.value_quantiles), (nxt, keys.value)):
            val = src.get(key, None)
            if val is None:
                raise KeyError(
                    f"the critic did not write {key!r}; its out_keys are "
                    f"{self.value_network.out_keys}. NestedCVaR needs V_alpha and the tail "
                    "atoms: use make_nested_cvar_critic, or set_keys(value=..., "
                    "value_quantiles=...)."
                )
            out.append(val)
        mean_key = getattr(self.value_network, "mean_key", None)  # NestedCVaRQCritic
        return (*out, None if mean_key is None else cur.get(mean_key, None))

    @dispatch
    def forward(
        self,
        tensordict: TensorDictBase,
        *,
        params: TensorDictBase | None = None,
        target_params: TensorDictBase | None = None,
        time_dim: int | None = None,
    ) -> TensorDictBase:
        """Write ``advantage``, ``value_target``, ``value`` and ``value_target_quantiles``.

        Args:
            tensordict: transitions with the critic's inputs at the root and under ``"next"``,
                and ``("next", "reward")``, ``("next", "done")``, ``("next", "terminated")``
                (``terminated`` defaults to ``done``).

        Keyword Args:
            params: functional critic parameters for ``x_t`` (detached here).
            target_params: parameters for ``V_alpha(x_{t+1})`` (a target network); default
                ``params``.
            time_dim: accepted for TorchRL compatibility and unused (transitions are scored
                one by one).

        Returns:
            the input, updated in place.
        """
        keys = self.tensor_keys
        reward, _, terminated, gamma = self._step_inputs(tensordict)
        with torch.no_grad():
            value, atoms, next_value, mean = self._values(tensordict, params, target_params)
            if value.shape != reward.shape or atoms.shape[:-1] != reward.shape[:-1]:
                raise RuntimeError(
                    f"critic outputs V {tuple(value.shape)} and atoms {tuple(atoms.shape)} do "
                    f"not match the reward {tuple(reward.shape)}: expected [..., 1] and "
                    "[..., K] against [..., 1]."
                )
            var = atoms[..., -1:]
            if mean is not None:  # an action-conditioned critic: VaR <= m(x, a) here
                var = torch.minimum(var, mean)
            y, g, adv = nested_cvar_advantage(
                reward,
                terminated,
                value,
                var,
                next_value,
                gamma,
                self.alpha,
                self.tail,
            )
            adv = self._standardised(adv)
        tensordict.set(keys.advantage, adv)
        tensordict.set(keys.value_target, g)
        tensordict.set(keys.value, value)
        tensordict.set(keys.value_target_quantiles, y)
        return tensordict


#: the estimator's and the loss's names of the head's three outputs, in the head's order
_HEAD_KEYS = ("event_logit", "y_other", "y_event")


@register_value_estimator(
    RiskValueEstimators.PremiumGAE, default_kwargs={"gamma": 0.99, "lmbda": 0.95}
)
class RiskPremiumGAE(RiskEstimatorBase):
    r"""GAE(lambda) on the premium-adjusted reward ``r~ = r + kappa(x, a)`` (module docstring).

    .. math::

        \kappa_t = \kappa\big(\hat p(x_t, a_t),\ \hat y_\mathrm{event}(x_t, a_t),\
            \hat y_\mathrm{other}(x_t, a_t)\big) \le 0, \qquad
        \delta_t = r_t + \kappa_t + \gamma (1 - \mathrm{terminated}_t) V(x_{t+1}) - V(x_t),

    ``A_t = sum_l (gamma lambda)^l delta_{t+l}`` (cut at ``done``) by TorchRL's
    :func:`~torchrl.objectives.value.functional.vec_generalized_advantage_estimate`, and
    ``value_target = A + V``. ``kappa`` is the closed form
    :func:`~firl_torchrl.risk.premium.two_point_kappa` (0 at ``alpha = 1``).

    Writes ``advantage``, ``value_target``, ``value`` (``V(x_t)``), ``kappa``
    (``("premium", "kappa")``) and ``premium_target`` (``("premium", "target")``): the head's
    regression target ``y_t = r_t + gamma (1 - terminated_t) V'(x_{t+1})`` with ``V'`` from
    ``target_params`` when given (a target critic), else from ``params``. All without gradients.

    Args:
        (all keyword-only)
        gamma: discount in ``[0, 1]``.
        lmbda: GAE lambda in ``[0, 1]``.
        value_network: a :class:`~firl_torchrl.modules.RiskPremiumCritic` (``V`` and the head).
        alpha: CVaR level in ``(0, 1]``. Defaults to ``0.1``.
        average_gae: standardise the advantage.
        vectorized: TorchRL's vectorised GAE kernel.
        time_dim: the input's time dimension (default: the one named ``"time"``, else the last).
        skip_existing, device, deactivate_vmap: TorchRL's.
        premium_params: ``"online"`` (default): ``kappa`` from the critic's own head
            (``params``); ``"target"``: from the head of the Polyak-averaged target critic
            (``target_params``, required then), which averages the head over the last updates,
            as a target network averages ``V``.
        premium_after_event: no premium until the head has seen an event (default
            ``False``): ``kappa = 0`` in every call until one after a batch that held an
            event (the buffer ``event_seen``, set without a host read and kept in
            ``state_dict``). An untrained head's ``p_hat`` is its prior, not the hazard; on a
            task whose falls come only once the policy moves (MuJoCo) that prior would price
            a risk nothing has shown yet.

    Keys (``set_keys``): TorchRL's estimator keys plus ``event`` (read under ``"next"``; default
    ``("task", "fall")``, the tasks' fall flag; ``"terminated"`` for any TorchRL env),
    ``kappa``, ``premium_target`` (written) and ``event_logit``, ``y_other``, ``y_event``
    (the head's outputs, read here; they start at the critic's head keys, and ``set_keys``
    points the critic's head at the new ones,
    :meth:`~firl_torchrl.modules.RiskPremiumCritic.set_head_keys`).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_risk_premium_critic
        >>> from firl_torchrl.objectives import RiskPremiumGAE
        >>> critic = make_risk_premium_critic(in_features=3, num_actions=2)
        >>> est = RiskPremiumGAE(gamma=0.99, lmbda=0.95, value_network=critic, alpha=0.1)
        >>> B, T = 4, 5
        >>> td = TensorDict(
        ...     {
        ...         "observation": torch.randn(B, T, 3),
        ...         "action": torch.randint(2, (B, T)),
        ...         "next": {
        ...             "observation": torch.randn(B, T, 3),
        ...             "reward": torch.randn(B, T, 1),
        ...             "done": torch.zeros(B, T, 1, dtype=torch.bool),
        ...             "terminated": torch.zeros(B, T, 1, dtype=torch.bool),
        ...             "task": {"fall": torch.zeros(B, T, 1, dtype=torch.bool)},
        ...         },
        ...     },
        ...     [B, T],
        ... )
        >>> td = est(td)
        >>> td["advantage"].shape, bool((td["premium", "kappa"] <= 0).all())
        (torch.Size([4, 5, 1]), True)
    """

    @dataclass
    class _AcceptedKeys(ValueEstimatorBase._AcceptedKeys):
        """TorchRL's estimator keys plus the premium keys.

        Attributes:
            event: the event flag under ``"next"`` (``[..., 1]`` bool). Defaults to
                ``("task", "fall")``.
            kappa: where ``kappa_t`` is written. Defaults to ``("premium", "kappa")``.
            premium_target: where ``y_t`` is written. Defaults to ``("premium", "target")``.
            event_logit, y_other, y_event: the head's outputs (read).
        """

        event: NestedKey = _keys.TASK_FALL
        kappa: NestedKey = PREMIUM_KAPPA
        premium_target: NestedKey = PREMIUM_TARGET
        event_logit: NestedKey = PREMIUM_EVENT_LOGIT
        y_other: NestedKey = PREMIUM_Y_OTHER
        y_event: NestedKey = PREMIUM_Y_EVENT

    default_keys = _AcceptedKeys
    _FROM_LOSS = ("alpha",)

    def __init__(
        self,
        *,
        gamma: float | torch.Tensor,
        lmbda: float | torch.Tensor,
        value_network: TensorDictModuleBase,
        alpha: float = 0.1,
        average_gae: bool = False,
        vectorized: bool = True,
        time_dim: int | None = None,
        skip_existing: bool | None = None,
        device: torch.device | None = None,
        deactivate_vmap: bool = False,
        premium_params: str = "online",
        premium_after_event: bool = False,
    ):
        if premium_params not in ("online", "target"):
            raise ValueError(
                f"premium_params={premium_params!r} must be 'online' (kappa from the critic's "
                "own head) or 'target' (from the Polyak-averaged target critic's head)."
            )
        if value_network is None or not hasattr(value_network, "head"):
            raise TypeError(
                "RiskPremiumGAE needs a RiskPremiumCritic as value_network (V(x) and the event "
                "head at (x, a)); build it with firl_torchrl.modules.make_risk_premium_critic, "
                f"got {type(value_network).__name__}."
            )
        super().__init__(
            value_network=value_network,
            differentiable=False,
            skip_existing=skip_existing,
            device=device,
            deactivate_vmap=deactivate_vmap,
        )
        self.alpha = alpha
        self._register_unit("gamma", gamma)
        self._register_unit("lmbda", lmbda)
        self.average_gae = average_gae
        self.vectorized = vectorized
        self.time_dim = time_dim
        self.premium_params = premium_params
        #: :meth:`compile_terms`' compiled network part, ``None`` while eager
        self._compiled_terms = None
        self.premium_after_event = bool(premium_after_event)
        if self.premium_after_event:
            #: whether a batch given to an earlier call held an event (``premium_after_event``)
            self.register_buffer("event_seen", torch.zeros((), dtype=torch.bool))
        # the head's outputs are read where the critic writes them
        self.set_keys(**dict(zip(_HEAD_KEYS, value_network.head_keys)))

    def set_keys(self, **kwargs) -> None:
        """TorchRL's ``set_keys``; a new ``event_logit``, ``y_other`` or ``y_event`` also points
        the critic's head at it (:meth:`~firl_torchrl.modules.RiskPremiumCritic.set_head_keys`),
        so the head writes where this estimator reads."""
        super().set_keys(**kwargs)
        net = self.__dict__.get("value_network")  # (TorchRL keeps it out of the submodules)
        if net is not None and any(name in kwargs for name in _HEAD_KEYS):
            net.set_head_keys(*self._head_keys())

    def _head_keys(self) -> tuple:
        k = self.tensor_keys
        return k.event_logit, k.y_other, k.y_event

    @property
    def alpha(self) -> float:
        """CVaR level in ``(0, 1]`` (validated when set)."""
        return self._alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        self._alpha = check_alpha(value)

    @property
    def in_keys(self):
        net_in = list(self.value_network.head.in_keys)
        k = self.tensor_keys
        return net_in + [
            _next(k.reward),
            _next(k.done),
            _next(k.terminated),
            _next(k.event),
            *[_next(x) for x in self.value_network.obs_keys],
        ]

    @property
    def out_keys(self):
        k = self.tensor_keys
        return [k.advantage, k.value_target, k.value, k.kappa, k.premium_target]

    def premium(self, tensordict: TensorDictBase, params=None, network=None) -> torch.Tensor:
        """``kappa(x, a)`` ``[..., 1]`` of the head at the input's pairs (no gradients): the
        estimator's critic's (with the functional ``params`` when given), or the head of
        ``network`` (a target copy with a head, ``FiRLLoss(target_head=True)``)."""
        net = self.value_network
        with torch.no_grad():
            pairs = tensordict.select(*net.head.in_keys, strict=False)
            if network is not None:
                out = network.head(pairs)
            else:
                out = self._call_net(net, pairs, params, "head")
            logit, y_other, y_event = (out.get(k) for k in self._head_keys())
            if self._alpha == 1.0:
                return torch.zeros_like(logit)
            return two_point_kappa(torch.sigmoid(logit), y_event, y_other, self._alpha, check=False)

    def _terms(
        self, cur, obs_next, reward, terminated, gamma, params, target_network, target_params
    ):
        """The network part of :meth:`forward`, before TorchRL's GAE kernel: ``V(x)``,
        ``V(x')``, ``kappa`` and the head's target ``y`` (what :meth:`compile_terms`
        compiles)."""
        value, next_value, next_target, head = self._critic_outputs(
            cur, obs_next, params, target_network, target_params
        )
        if value.shape != reward.shape:
            raise RuntimeError(
                f"the critic's V {tuple(value.shape)} does not match the reward "
                f"{tuple(reward.shape)}: expected [..., 1]."
            )
        if self._alpha == 1.0:
            kappa = torch.zeros_like(reward)
        else:
            logit, y_other, y_event = head
            kappa = two_point_kappa(
                torch.sigmoid(logit), y_event, y_other, self._alpha, check=False
            )
        not_term = (~terminated.bool()).to(reward.dtype)
        y = reward + gamma * not_term * next_target
        return value, next_value, kappa, y

    def compile_terms(self, **compile_kwargs) -> RiskPremiumGAE:
        """``torch.compile`` the network part of each call (:meth:`_terms`: ``V`` on
        ``[x; x']``, the head, the target's ``V'``, ``kappa``, ``y``), the recipes' fast path
        (``compile=true``). TorchRL's GAE kernel after it stays eager: it splits the batch
        into trajectories at ``done``, a shape that changes with every batch. The values equal
        the eager ones within float32 rounding. Returns ``self``."""
        self._compiled_terms = torch.compile(self._terms, **compile_kwargs)
        return self

    def _critic_outputs(self, cur, obs_next, params, target_network, target_params):
        """``V(x)``, ``V(x')``, the target's ``V'(x')`` and the head's three outputs at
        ``(x, a)``. ``V(x)`` and ``V(x')`` come from one call on the stacked ``[x; x']``, as
        TorchRL's GAE does (the critic is row-wise, so each row is what a call on its own
        half gives)."""
        net = self.value_network
        n = cur.batch_size[0]
        both = torch.cat([cur.select(*net.obs_keys), obs_next], 0)
        v = self._call_net(net, both, params).get(net.value_key)
        value, next_value = v[:n], v[n:]
        if self.premium_params == "target" and target_network is not None:
            out = target_network.head(cur)
        else:
            head_params = params if self.premium_params == "online" else target_params.detach()
            out = self._call_net(net, cur, head_params, "head")
        head = tuple(out.get(key) for key in self._head_keys())
        if target_network is not None:
            next_target = target_network(obs_next.copy()).get(net.value_key)
        elif target_params is not None:
            next_target = self._call_net(net, obs_next.copy(), target_params.detach()).get(
                net.value_key
            )
        else:
            next_target = next_value
        return value, next_value, next_target, head

    @dispatch
    def forward(
        self,
        tensordict: TensorDictBase,
        *,
        params: TensorDictBase | None = None,
        target_params: TensorDictBase | None = None,
        target_network: TensorDictModuleBase | None = None,
        time_dim: int | None = None,
    ) -> TensorDictBase:
        """Write the advantage and the targets (see the class docstring).

        Args:
            tensordict: ``[*B, T]`` transitions with the critic's inputs and the action at the
                root, the observation, ``reward``, ``done``, ``terminated`` and the event flag
                under ``"next"``.

        Keyword Args:
            params: functional critic parameters (detached here).
            target_network: the target critic for the head's ``y`` targets, a module called
                as the critic is (:meth:`RiskPremiumCritic.target_copy
                <firl_torchrl.modules.RiskPremiumCritic.target_copy>`, what
                :class:`~firl_torchrl.objectives.FiRLLoss` keeps with ``delay_value``).
            target_params: instead of ``target_network``, functional parameters of the whole
                critic (V and the head) for it.
            time_dim: overrides the time dimension.
        """
        self._check_time_dim(tensordict)
        k = self.tensor_keys
        reward, done, terminated, gamma = self._step_inputs(tensordict)
        nxt = tensordict.get("next")
        if self._alpha < 1.0 and nxt.get(k.event, None) is None:
            raise KeyError(
                f"RiskPremiumGAE needs the event flag {_next(k.event)!r} (the head's "
                "classifier target); set_keys(event='terminated') for an env without a fall "
                "flag."
            )
        net = self.value_network
        if params is not None:
            params = params.detach()
        if target_network is not None and target_params is not None:
            raise ValueError("pass target_network or target_params, not both.")
        with torch.no_grad():
            cur = tensordict.select(*net.head.in_keys, strict=False).copy()
            if self.premium_params == "target":
                if target_params is None and target_network is None:
                    raise ValueError(
                        "premium_params='target' reads kappa from the target critic's head, "
                        "but no target critic was given; build the loss with "
                        "delay_value=True, target_head=True (method.loss.delay_value=true "
                        "method.loss.target_head=true) or set premium_params='online'."
                    )
                if target_network is not None and getattr(target_network, "head_net", 1) is None:
                    raise ValueError(
                        "premium_params='target' reads kappa from the target critic's head, "
                        "but this target critic keeps V only; build the loss with "
                        "target_head=True (method.loss.target_head=true) or set "
                        "premium_params='online'."
                    )
            obs_next = nxt.select(*net.obs_keys)
            terms = self._compiled_terms or self._terms
            value, next_value, kappa, y = terms(
                cur, obs_next, reward, terminated, gamma, params, target_network, target_params
            )
            if self.premium_after_event:  # (0 until an earlier call's batch held an event)
                kappa = kappa * self.event_seen
                event = nxt.get(k.event, None)
                if event is not None:
                    self.event_seen |= event.any()
            time_dim = self._get_time_dim(time_dim, tensordict)
            adv, value_target = self._gae(
                gamma, value, next_value, reward + kappa, done, terminated, time_dim
            )
            adv = self._standardised(adv)
        tensordict.set(k.advantage, adv)
        tensordict.set(k.value_target, value_target)
        tensordict.set(k.value, value)
        tensordict.set(k.kappa, kappa)
        tensordict.set(k.premium_target, y)
        return tensordict
