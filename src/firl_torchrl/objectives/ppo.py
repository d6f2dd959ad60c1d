"""What the losses of firl-torchrl share: the value-estimator key plumbing
(:class:`EstimatorKeys`) and the clipped-PPO base (:class:`RiskClipPPOLoss`).

:class:`~firl_torchrl.objectives.FiRLNestedLoss`, :class:`~firl_torchrl.objectives.FiRLLoss`
and :class:`~firl_torchrl.objectives.CVaRPPOLoss` subclass TorchRL's
:class:`~torchrl.objectives.ClipPPOLoss` through it. Their constructors take ClipPPOLoss's
keyword arguments (``clip_epsilon``, ``entropy_bonus``, ``entropy_coeff``, ``critic_coeff``,
``normalize_advantage``, ``separate_losses``, ``reduction``, ``device``, ...) as ``**kwargs``
and hand them on unchanged, so the defaults are TorchRL's.
"""

from __future__ import annotations

from tensordict import TensorDictParams
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.utils import dispatch_value_estimator

from firl_torchrl._compat import make_target_param

__all__ = ["EstimatorKeys", "RiskClipPPOLoss"]


class EstimatorKeys:
    """The value-estimator plumbing of a loss that owns its estimator (a mixin before a
    TorchRL ``LossModule``).

    ``_VE_KEYS`` names the loss keys handed to the value estimator (each one the estimator
    accepts) by :meth:`make_value_estimator` and on every ``set_keys``; ``None`` keeps the
    LossModule's own plumbing. :meth:`_estimator_hyperparams` adds a loss's defaults.
    """

    #: loss keys forwarded to the value estimator; ``None``: the LossModule's own plumbing
    _VE_KEYS: tuple[str, ...] | None = None

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        if self._VE_KEYS is None:
            return super()._forward_value_estimator_keys(**kwargs)
        if getattr(self, "_value_estimator", None) is not None:
            fields = self._value_estimator._AcceptedKeys.__dataclass_fields__
            self._value_estimator.set_keys(
                **{n: getattr(self.tensor_keys, n) for n in self._VE_KEYS if n in fields}
            )
        self._set_in_keys()

    def _estimator_hyperparams(self, hyperparams: dict) -> dict:
        """The estimator's hyperparameters (a subclass adds its defaults)."""
        return hyperparams

    def make_value_estimator(self, value_type=None, **hyperparams):
        """Build the value estimator of ``value_type`` (default: the loss's
        ``default_value_estimator``) on the critic with the loss's keys; the estimator's
        ``for_loss`` takes the loss's risk attributes (``alpha``, ``tail``) unless given. An
        instance or subclass of ``ValueEstimatorBase`` is accepted as in TorchRL (it must
        write the targets the loss reads)."""
        if self._VE_KEYS is None:
            return super().make_value_estimator(value_type, **hyperparams)
        value_type, hp = self._prepare_value_estimator_kwargs(value_type, **hyperparams)
        if value_type is None:
            return self
        dispatch_value_estimator(
            self,
            value_type,
            supported=self.SUPPORTED_VALUE_ESTIMATORS,
            tensor_keys={n: getattr(self.tensor_keys, n) for n in self._VE_KEYS},
            **self._estimator_hyperparams(hp),
        )


class RiskClipPPOLoss(EstimatorKeys, ClipPPOLoss):
    """ClipPPOLoss with the key plumbing of a loss that owns its value estimator.

    * ``out_keys``: ``loss_objective``, ``clip_fraction``, the entropy terms, then
      :meth:`_critic_out_keys` (ClipPPOLoss's by default), the ratio diagnostics and
      :meth:`_extra_out_keys`;
    * the value-estimator keys of :class:`EstimatorKeys` (``_VE_KEYS``; ``None``, the
      default, keeps ClipPPOLoss's own);
    * :meth:`_make_target_critic`: the target critic of ``delay_value=True``.
    """

    @property
    def out_keys(self):
        if self._out_keys is None:
            keys = ["loss_objective", "clip_fraction"]
            if self.entropy_bonus:
                keys.extend(["entropy", "loss_entropy"])
            keys.extend(self._critic_out_keys())
            keys.extend(["ESS", "kl_approx", "max_ratio", "mean_ratio"])
            keys.extend(self._extra_out_keys())
            self._out_keys = keys
        return self._out_keys

    @out_keys.setter
    def out_keys(self, values):
        self._out_keys = values

    def _critic_out_keys(self) -> list[str]:
        """The critic's entries of the output (ClipPPOLoss's)."""
        return ["loss_critic", *(["value_clip_fraction"] if self.clip_value else [])]

    def _extra_out_keys(self) -> list[str]:
        """Entries after ClipPPOLoss's (a subclass's diagnostics)."""
        return []

    def _make_target_critic(self) -> None:
        """``target_critic_network_params``: what ``convert_to_functional(...,
        create_target_params=True)`` builds, for the critic ClipPPOLoss has already made
        functional (TorchRL's ``SoftUpdate``/``HardUpdate`` move it)."""
        self.target_critic_network_params = TensorDictParams(
            self.critic_network_params.apply(make_target_param(clone=True), filter_empty=False),
            no_convert=True,
        )
        self._has_update_associated["critic_network"] = False
