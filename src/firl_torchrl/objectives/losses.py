"""QuantileCriticLoss and FiRLNestedLoss: distributional critic + CVaR-advantage clipped PPO."""

from __future__ import annotations

import functools
from contextlib import nullcontext
from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torchrl.objectives import ClipPPOLoss, LossModule

from firl_torchrl._deprecated import renamed
from firl_torchrl.keys import STATE_VALUE_QUANTILES, VALUE_TARGET_QUANTILES
from firl_torchrl.objectives.ppo import EstimatorKeys, RiskClipPPOLoss
from firl_torchrl.objectives.value import (
    CVaRGAE,
    NestedCVaR,
    RiskValueEstimators,
    _check_tail,
    _next,
)
from firl_torchrl.risk.cvar import Tail, check_alpha, equal_mass_cvar
from firl_torchrl.risk.quantile import (
    QuantileHuberFunction,
    check_kappa,
    check_tail_levels,
    quantile_levels,
    tail_quantile_levels,
)

#: what the critic learns: ``"nested"`` (one-step targets on the scalar V_alpha, the nested
#: CVaR; NestedCVaR) or ``"return"`` (the return distribution, atom by atom; CVaRGAE)
CriticTarget = Literal["nested", "return"]
_CRITIC_TARGETS = ("nested", "return")

__all__ = ["QuantileCriticLoss", "FiRLNestedLoss"]

_REDUCTIONS = ("none", "mean", "sum")


def _check_reduction(reduction: str | None) -> str:
    reduction = "mean" if reduction is None else reduction
    if reduction not in _REDUCTIONS:
        raise ValueError(f"reduction must be one of {_REDUCTIONS}, got reduction={reduction!r}.")
    return reduction


@functools.lru_cache(maxsize=16)
def _levels(num_quantiles: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """:func:`quantile_levels`, cached per (K, dtype, device); read-only by convention."""
    return quantile_levels(num_quantiles, dtype=dtype, device=device)


@functools.lru_cache(maxsize=32)
def _tail_levels(
    num_quantiles: int, alpha: float, tail: str, dtype: torch.dtype, device: torch.device
) -> torch.Tensor:
    """:func:`tail_quantile_levels` for the lower tail, ``1 - levels`` for the upper (cached)."""
    taus = tail_quantile_levels(num_quantiles, alpha, dtype=torch.float64, device=device)
    if tail == "upper" and alpha < 1.0:
        taus = 1.0 - taus
    return taus.to(dtype)


def _nested_regression(
    atoms: torch.Tensor,
    value: torch.Tensor,
    y: torch.Tensor,
    g: torch.Tensor,
    taus: torch.Tensor,
    kappa: float,
    quantile_reduction: str,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    r"""The nested critic's loss per sample ``[...]`` and two detached diagnostics.

    .. math::

        \mathcal L = \sum_i \rho^\kappa_{\tau_i}(y - q_i(x)) + \tfrac12 (V_\alpha(x) - g)^2

    the quantile-Huber loss of the tail atoms against the one-step target ``y`` (one sample)
    at the tail levels ``taus``, and least squares of the CVaR head onto the
    Rockafellar-Uryasev target ``g`` (least squares, not Huber: only the mean of ``g`` is
    CVaR). ``cvar_value``: the batch mean of ``V_alpha(x)``; ``quantile_spread``: the mean
    of ``max_i q_i - min_i q_i``.
    """
    loss = QuantileHuberFunction.apply(atoms, y.detach(), taus, kappa, quantile_reduction == "mean")
    loss = loss + 0.5 * (value - g.detach()).squeeze(-1).pow(2)
    with torch.no_grad():
        spread = (atoms.amax(-1) - atoms.amin(-1)).mean()
        cvar_value = value.detach().mean()
    return loss, cvar_value, spread


def _quantile_regression(
    pred: torch.Tensor,
    target: torch.Tensor,
    kappa: float,
    quantile_reduction: str,
    alpha: float,
    tail: Tail,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-sample quantile-Huber loss ``[...]`` and two detached diagnostics (scalars).

    ``cvar_value``: the mean over the batch of ``CVaR_alpha(Z(x))``; ``quantile_spread``: the
    mean of ``max_i Z_i - min_i Z_i`` (0 means the critic collapsed to its mean).
    """
    # kappa and the reduction were validated by the loss's constructor: call the kernel of
    # quantile_huber_loss directly, with cached levels (one minibatch = one call)
    taus = _levels(pred.shape[-1], pred.dtype, pred.device)
    loss = QuantileHuberFunction.apply(
        pred, target.detach(), taus, kappa, quantile_reduction == "mean"
    )
    with torch.no_grad():  # alpha and tail were validated by the loss's constructor
        atoms = pred.detach()
        cvar_value = equal_mass_cvar(atoms, alpha, tail, -1).mean()
        spread = (atoms.amax(-1) - atoms.amin(-1)).mean()
    return loss, cvar_value, spread


def _missing_target_error(key: NestedKey) -> KeyError:
    return KeyError(
        f"the key {key!r} (the critic's quantile targets) is missing from the input. Run "
        "`loss.value_estimator(data)` (a CVaRGAE) on the [B, T] batch before splitting it, "
        "or leave the advantage out so that the loss computes both."
    )


class _CVaRLevel:
    """The ``alpha`` attribute of the risk losses: validated whenever it is set (the losses
    skip per-call checks), and passed on to a :class:`CVaRGAE` value estimator already built."""

    @property
    def alpha(self) -> float:
        """CVaR level in ``(0, 1]``."""
        return self._alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        value = check_alpha(value)
        levels = getattr(self, "_quantile_levels", None)
        if levels is not None:
            check_tail_levels(levels, value)
        self._alpha = value
        if isinstance(getattr(self, "_value_estimator", None), (CVaRGAE, NestedCVaR)):
            self._value_estimator.alpha = self._alpha

    @staticmethod
    def _check_risk_args(alpha, tail, kappa, quantile_reduction) -> tuple:
        """The validated ``(alpha, tail, kappa, quantile_reduction)`` of a constructor."""
        if quantile_reduction not in ("sum", "mean"):
            raise ValueError(
                f"quantile_reduction must be 'sum' or 'mean', got {quantile_reduction!r}."
            )
        return check_alpha(alpha), _check_tail(tail), check_kappa(kappa), quantile_reduction

    def _set_critic_target(self, critic_target: str, quantile_levels, alpha: float) -> None:
        """Validate and store ``critic_target`` and the optional explicit tail levels."""
        if critic_target not in _CRITIC_TARGETS:
            raise ValueError(
                f"critic_target must be 'nested' (one-step targets on V_alpha: the nested "
                f"CVaR, estimator NestedCVaR) or 'return' (the return distribution atom by "
                f"atom, estimator CVaRGAE), got critic_target={critic_target!r}."
            )
        self.critic_target = critic_target
        if quantile_levels is not None:
            if critic_target != "nested":
                raise ValueError(
                    "quantile_levels applies to critic_target='nested' only (a return critic "
                    "uses the midpoint levels quantile_levels(K)); leave it unset."
                )
            quantile_levels = torch.as_tensor(quantile_levels, dtype=torch.float64)
            check_tail_levels(quantile_levels, alpha)
        self._quantile_levels = quantile_levels

    @property
    def default_value_estimator(self):
        """:class:`NestedCVaR` for ``critic_target="nested"``, :class:`CVaRGAE` otherwise."""
        if getattr(self, "critic_target", "return") == "nested":
            return RiskValueEstimators.NestedCVaR
        return RiskValueEstimators.CVaRGAE

    @property
    def SUPPORTED_VALUE_ESTIMATORS(self) -> tuple:  # noqa: N802 (TorchRL's name)
        return (self.default_value_estimator,)

    def _nested_levels(self, atoms: torch.Tensor) -> torch.Tensor:
        if self._quantile_levels is None:
            levels = _tail_levels.__wrapped__ if torch.compiler.is_compiling() else _tail_levels
            return levels(atoms.shape[-1], self._alpha, self.tail, atoms.dtype, atoms.device)
        if self._quantile_levels.numel() != atoms.shape[-1]:
            raise ValueError(
                f"quantile_levels has {self._quantile_levels.numel()} levels but the critic "
                f"writes {atoms.shape[-1]} atoms; pass tail_quantile_levels(K, alpha) with "
                f"K={atoms.shape[-1]}."
            )
        taus = self._quantile_levels.to(atoms)
        return 1.0 - taus if (self.tail == "upper" and self._alpha < 1.0) else taus

    def _critic_loss(self, critic, tensordict: TensorDictBase):
        """``(loss [...], cvar_value, quantile_spread)`` of the critic on ``tensordict``."""
        keys = self.tensor_keys
        target = tensordict.get(keys.value_target_quantiles, None)
        if target is None:
            raise _missing_target_error(keys.value_target_quantiles)
        out = critic(tensordict)
        pred = out.get(keys.value_quantiles, None)
        if pred is None:
            raise KeyError(
                f"the critic did not write {keys.value_quantiles!r}; its out_keys are "
                f"{critic.out_keys}. Use set_keys(value_quantiles=...)."
            )
        if self.critic_target == "return":
            return _quantile_regression(
                pred, target, self.kappa, self.quantile_reduction, self._alpha, self.tail
            )
        value = out.get(keys.value, None)
        g = tensordict.get(keys.value_target, None)
        if value is None or g is None or target.shape[-1] != 1:
            raise KeyError(
                f"critic_target='nested' needs the critic's V_alpha under {keys.value!r} "
                f"(make_nested_cvar_critic writes it; got out_keys {critic.out_keys}) and the "
                f"NestedCVaR targets {keys.value_target!r} [..., 1] and "
                f"{keys.value_target_quantiles!r} [..., 1] (got "
                f"{None if target is None else tuple(target.shape)}). Use critic_target="
                "'return' for a critic of the return distribution (CVaRGAE)."
            )
        loss, cvar_value, spread = _nested_regression(
            pred, value, target, g, self._nested_levels(pred), self.kappa, self.quantile_reduction
        )
        mean_key = getattr(critic, "mean_key", None)  # NestedCVaRQCritic: m(x, a) onto y
        if mean_key is not None:
            loss = loss + 0.5 * (out.get(mean_key) - target.detach()).squeeze(-1).pow(2)
        return loss, cvar_value, spread


class QuantileCriticLoss(_CVaRLevel, EstimatorKeys, LossModule):
    r"""Quantile-Huber regression of a quantile critic onto distributional targets.

    ``critic_target="nested"`` (default): the nested-CVaR critic of
    :class:`~firl_torchrl.objectives.NestedCVaR` (tail atoms at
    :func:`~firl_torchrl.risk.tail_quantile_levels` against the one-step target ``y``, plus
    least squares of the ``V_alpha`` head onto the Rockafellar-Uryasev target; see
    ``_nested_regression``). ``critic_target="return"``: the return distribution,

    .. math::

        \mathcal L(\phi) = \sum_{i=1}^K \frac1{K'} \sum_{j=1}^{K'}
            \rho^\kappa_{\tau_i}\big(y_j - Z_{\phi,i}(x)\big)

    with ``y`` the ``"value_target_quantiles"`` written by :class:`CVaRGAE` (by default the
    atom-wise TD target ``r + gamma (1 - terminated) Z_target(x')``); see
    :func:`~firl_torchrl.risk.quantile_huber_loss` for the conventions (divides by kappa,
    sums over predicted atoms, averages over target atoms). The targets are detached. If the
    input lacks them, the loss runs its value estimator on the (``[*B, T]``) input first.

    Args:
        critic_network: the quantile critic: :func:`~firl_torchrl.modules.make_nested_cvar_critic`
            (nested) or :func:`~firl_torchrl.modules.make_quantile_critic` (return).

    Keyword Args:
        alpha: CVaR level used by the value estimator, the tail levels and the
            ``cvar_value`` diagnostic. Defaults to ``0.1``.
        critic_target: ``"nested"`` (default; estimator :class:`NestedCVaR`) or ``"return"``
            (estimator :class:`CVaRGAE`, the return distribution as in rsl_rl's DPPO).
        quantile_levels: explicit tail levels ``[K]`` for the nested critic (default
            ``tail_quantile_levels(K, alpha)``); they must fit ``alpha``.
        tail: ``"lower"`` (returns, default) or ``"upper"`` (costs).
        kappa: Huber threshold, ``0`` for the pinball loss. Defaults to ``0.0``: the Huber
            loss (``1``) biases the tail atoms of a point mass, which the nested target
            amplifies (docs/risk.md); the recipes use ``0`` too.
        quantile_reduction: ``"sum"`` (default) or ``"mean"`` over predicted atoms.
        delay_value: keep a target copy of the critic in ``target_critic_network_params``
            for TorchRL's :class:`~torchrl.objectives.SoftUpdate` /
            :class:`~torchrl.objectives.HardUpdate`. Defaults to ``False``.
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"`` over the batch.

    Outputs: ``loss_critic``; diagnostics ``cvar_value``, ``quantile_spread``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_quantile_critic
        >>> from firl_torchrl.objectives import QuantileCriticLoss
        >>> critic = make_quantile_critic(8, in_features=3)
        >>> loss = QuantileCriticLoss(critic, alpha=0.25, critic_target="return")
        >>> loss.make_value_estimator(gamma=0.9, lmbda=0.0)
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
        >>> out = loss(td)
        >>> out["loss_critic"].shape, sorted(out.keys())
        (torch.Size([]), ['cvar_value', 'loss_critic', 'quantile_spread'])
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable keys of :class:`QuantileCriticLoss`.

        Attributes:
            value_quantiles: critic atoms ``[..., K]``. Defaults to ``"state_value_quantiles"``.
            value_target_quantiles: targets ``[..., K']``. Defaults to ``"value_target_quantiles"``.
            advantage, value_target, value, reward, done, terminated: forwarded to the
                value estimator (TorchRL's names and defaults).
        """

        value_quantiles: NestedKey = STATE_VALUE_QUANTILES
        value_target_quantiles: NestedKey = VALUE_TARGET_QUANTILES
        advantage: NestedKey = "advantage"
        value_target: NestedKey = "value_target"
        value: NestedKey = "state_value"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"

    default_keys = _AcceptedKeys

    critic_network: TensorDictModule
    critic_network_params: TensorDictParams
    target_critic_network_params: TensorDictParams

    def __init__(
        self,
        critic_network: TensorDictModule,
        *,
        alpha: float = 0.1,
        tail: Tail = "lower",
        kappa: float = 0.0,
        quantile_reduction: Literal["sum", "mean"] = "sum",
        critic_target: CriticTarget = "nested",
        quantile_levels: torch.Tensor | None = None,
        delay_value: bool = False,
        reduction: str | None = None,
    ):
        super().__init__()
        self._in_keys = None
        risk = self._check_risk_args(alpha, tail, kappa, quantile_reduction)
        self._set_critic_target(critic_target, quantile_levels, risk[0])
        self.alpha, self.tail, self.kappa, self.quantile_reduction = risk
        self.reduction = _check_reduction(reduction)
        self.delay_value = delay_value
        self.convert_to_functional(
            critic_network, "critic_network", create_target_params=delay_value
        )

    def _set_in_keys(self):
        keys = list(self.critic_network.in_keys)
        keys += [_next(k) for k in self.critic_network.in_keys]
        keys += [
            _next(self.tensor_keys.reward),
            _next(self.tensor_keys.done),
            _next(self.tensor_keys.terminated),
        ]
        self._in_keys = list(dict.fromkeys(keys))

    @property
    def in_keys(self):
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    @in_keys.setter
    def in_keys(self, values):
        self._in_keys = values

    @property
    def out_keys(self):
        return ["loss_critic", "cvar_value", "quantile_spread"]

    #: the loss keys forwarded to the value estimator (its set_keys names)
    _VE_KEYS = (
        "advantage",
        "value_target",
        "value",
        "reward",
        "done",
        "terminated",
        "value_quantiles",
        "value_target_quantiles",
    )

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = tensordict.clone(False)
        keys = self.tensor_keys
        target = tensordict.get(keys.value_target_quantiles, None)
        if target is None:
            if tensordict.batch_dims < 1:
                raise _missing_target_error(keys.value_target_quantiles)
            self.value_estimator(
                tensordict,
                params=self.critic_network_params.detach(),
                target_params=self.target_critic_network_params,
            )
            target = tensordict.get(keys.value_target_quantiles)
        with self.critic_network_params.to_module(self.critic_network, preserve_module_state=False):
            loss, cvar_value, spread = self._critic_loss(self.critic_network, tensordict)
        return TensorDict(
            {
                "loss_critic": self._reduce_loss(loss, tensordict),
                "cvar_value": cvar_value,
                "quantile_spread": spread,
            }
        )


class FiRLNestedLoss(_CVaRLevel, RiskClipPPOLoss):
    r"""FiRL-AC: clipped PPO on the CVaR advantage, a quantile critic, and an entropy bonus.

    The loss of the recipes' ``method=firl_nested`` and ``method=dist_ppo`` (``method=firl`` is
    :class:`~firl_torchrl.objectives.FiRLLoss`).

    * actor: TorchRL's :class:`~torchrl.objectives.ClipPPOLoss` objective (this class
      subclasses it, so clipping, ``normalize_advantage``, composite actions,
      ``entropy_coeff`` maps, ``delay_actor`` ... behave as there) on the advantage of the
      value estimator: with ``critic_target="nested"`` (default) the one-step
      Rockafellar-Uryasev advantage of :class:`~firl_torchrl.objectives.NestedCVaR`, which
      scores this step's randomness by CVaR (the nested, time-consistent CVaR
      actor-critic of DESIGN.md); with ``critic_target="return"`` GAE on
      ``V_alpha(x) = CVaR_alpha(Z(x))`` of a return-distribution critic
      (:class:`CVaRGAE`: rsl_rl's DPPO; it scores the step's own randomness by its mean);
    * critic: the regression of :class:`QuantileCriticLoss` (same ``critic_target``),
      times ``critic_coeff``;
    * entropy: ``-entropy_coeff * H[pi]``. Keep it positive with the nested advantage:
      the CVaR counts the policy's own exploration noise as risk.

    With ``alpha=1`` this is PPO on the mean (TD(0) advantages for ``"nested"``).
    The advantage is computed with detached critic parameters, so ``loss_objective`` and
    ``loss_entropy`` never reach the critic, and ``loss_critic`` never reaches the actor
    (unless the two share parameters).

    Args:
        actor_network: a probabilistic actor (e.g. :func:`~firl_torchrl.modules.make_tanh_normal_actor`).
        critic_network: :func:`~firl_torchrl.modules.make_nested_cvar_critic` (nested) or
            :func:`~firl_torchrl.modules.make_quantile_critic` (return).

    Keyword Args:
        alpha: CVaR level of the advantage, in ``(0, 1]``. Defaults to ``0.1``.
        critic_target: ``"nested"`` (default) or ``"return"``, see above.
        quantile_levels: explicit tail levels of the nested critic (must fit ``alpha``).
        tail: ``"lower"`` (default; the critic models returns) or ``"upper"``.
        kappa: quantile-Huber threshold (``0``: pinball). Defaults to ``0.0`` (the
            recipes' value; ``1`` biases a point mass's tail atoms, docs/risk.md).
        quantile_reduction: ``"sum"`` (default) or ``"mean"`` over predicted atoms.
        delay_value: keep a target critic (``target_critic_network_params``) for
            ``SoftUpdate``/``HardUpdate``; CVaRGAE then bootstraps ``Z(x')`` from it.
        clip_epsilon, entropy_bonus, entropy_coeff, critic_coeff, normalize_advantage,
        separate_losses, reduction, device, ...: as in ClipPPOLoss. ``clip_value`` is not
        supported (value clipping is not defined for a set of atoms).

    Outputs: ``loss_objective``, ``loss_critic``, ``loss_entropy``; diagnostics
    ``clip_fraction``, ``kl_approx``, ``entropy``, ``ESS``, ``max_ratio``, ``mean_ratio``,
    ``cvar_value`` (mean CVaR of the predicted atoms), ``quantile_spread``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_nested_cvar_critic, make_tanh_normal_actor
        >>> from firl_torchrl.objectives import FiRLNestedLoss
        >>> actor = make_tanh_normal_actor(action_dim=2, in_features=3)
        >>> critic = make_nested_cvar_critic(16, in_features=3)
        >>> loss = FiRLNestedLoss(actor, critic, alpha=0.1, entropy_coeff=0.01)
        >>> loss.make_value_estimator(gamma=0.99)  # NestedCVaR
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
        >>> with torch.no_grad():
        ...     td = actor(td)  # action and action_log_prob
        >>> out = loss(td)
        >>> total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
        >>> total.backward()
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_entropy', 'loss_objective']
    """

    @dataclass
    class _AcceptedKeys(ClipPPOLoss._AcceptedKeys):
        """ClipPPOLoss's keys plus the quantile keys.

        Attributes:
            value: where the value estimator writes ``V_alpha(x)`` (``"state_value"``).
            value_quantiles: critic atoms. Defaults to ``"state_value_quantiles"``.
            value_target_quantiles: critic targets. Defaults to ``"value_target_quantiles"``.
        """

        value_quantiles: NestedKey = STATE_VALUE_QUANTILES
        value_target_quantiles: NestedKey = VALUE_TARGET_QUANTILES

    default_keys = _AcceptedKeys

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        critic_network: TensorDictModule,
        *,
        alpha: float = 0.1,
        tail: Tail = "lower",
        kappa: float = 0.0,
        quantile_reduction: Literal["sum", "mean"] = "sum",
        critic_target: CriticTarget = "nested",
        quantile_levels: torch.Tensor | None = None,
        delay_value: bool = False,
        reduction: str | None = None,
        **kwargs,
    ):
        if critic_network is None:
            raise TypeError("FiRLNestedLoss needs a quantile critic_network.")
        if kwargs.get("clip_value"):
            raise ValueError(
                "clip_value is not supported by FiRLNestedLoss: PPO value clipping is defined for a "
                "scalar value, not for a set of quantile atoms. Leave it unset."
            )
        kwargs.pop("clip_value", None)
        kwargs.setdefault("log_explained_variance", False)
        risk = self._check_risk_args(alpha, tail, kappa, quantile_reduction)
        self._set_critic_target(critic_target, quantile_levels, risk[0])
        super().__init__(
            actor_network, critic_network, reduction=_check_reduction(reduction), **kwargs
        )
        self._alpha, self.tail, self.kappa, self.quantile_reduction = risk
        self.delay_value = delay_value
        if delay_value:
            self._make_target_critic()

    def _critic_out_keys(self) -> list[str]:
        return ["loss_critic", "cvar_value", "quantile_spread"] if self._has_critic else []

    _VE_KEYS = (
        "advantage",
        "value_target",
        "value",
        "reward",
        "done",
        "terminated",
        "sample_log_prob",
        "value_quantiles",
        "value_target_quantiles",
    )

    def loss_critic(self, tensordict: TensorDictBase):
        """The critic regression ``[..., 1]`` (times ``critic_coeff``) and two diagnostics.

        Returns ``(loss, cvar_value, quantile_spread)``: the same three slots as
        ``ClipPPOLoss.loss_critic`` (``loss, value_clip_fraction, explained_variance``), which
        FiRLNestedLoss leaves unused (no value clipping, no explained variance for atoms). The
        two detached scalars are the mean CVaR of the predicted atoms and their spread;
        :meth:`forward` writes them to its output as ``cvar_value`` / ``quantile_spread``.
        """
        if self.separate_losses:
            tensordict = tensordict.detach()
        ctx = (
            self.critic_network_params.to_module(self.critic_network, preserve_module_state=False)
            if self.functional
            else nullcontext()
        )
        with ctx:
            loss, cvar_value, spread = self._critic_loss(self.critic_network, tensordict)
        return self.critic_coeff * loss.unsqueeze(-1), cvar_value, spread

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if (
            tensordict.get(self.tensor_keys.advantage, None) is not None
            and tensordict.get(self.tensor_keys.value_target_quantiles, None) is None
            and self._has_critic
        ):
            raise _missing_target_error(self.tensor_keys.value_target_quantiles)
        td_out = super().forward(tensordict)
        # ClipPPOLoss.forward writes loss_critic's 2nd/3rd slots under its own names
        if self._has_critic:
            td_out.set("cvar_value", td_out.pop("value_clip_fraction"))
            td_out.set("quantile_spread", td_out.pop("explained_variance"))
        return td_out


# FiRLLoss is the risk-premium learner now (objectives.premium); the old name of this module's
# nested learner reads it for one release
__getattr__ = renamed(__name__, {"FiRLLoss": f"{__name__}.FiRLNestedLoss"})
