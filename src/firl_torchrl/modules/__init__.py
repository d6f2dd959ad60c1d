"""firl_torchrl.modules: the critics and actor builders (TensorDictModules).

See shared/DESIGN.md. The critics (:mod:`firl_torchrl.modules.critics`: scalar, quantile,
nested CVaR, risk premium) write ``"state_value"`` ``[..., 1]`` and, the distributional ones,
``"state_value_quantiles"`` ``[..., K]``; the actors are
:class:`~torchrl.modules.ProbabilisticActor` instances that write ``"action"`` and its
log-probability.
"""

from firl_torchrl.modules.actors import make_categorical_actor, make_tanh_normal_actor
from firl_torchrl.modules.critics import (
    STATE_ACTION_MEAN,
    STATE_VALUE,
    STATE_VALUE_QUANTILES,
    VALUE_TARGET_QUANTILES,
    NestedCVaRQCritic,
    PremiumEventHead,
    RandomFourierFeatures,
    RiskPremiumCritic,
    TwoPartEventHead,
    make_nested_cvar_critic,
    make_quantile_critic,
    make_risk_premium_critic,
    make_scalar_critic,
    orthogonal_init_,
)

__all__ = [
    "NestedCVaRQCritic",
    "PremiumEventHead",
    "RandomFourierFeatures",
    "RiskPremiumCritic",
    "TwoPartEventHead",
    "STATE_ACTION_MEAN",
    "STATE_VALUE",
    "STATE_VALUE_QUANTILES",
    "VALUE_TARGET_QUANTILES",
    "make_categorical_actor",
    "make_nested_cvar_critic",
    "make_quantile_critic",
    "make_risk_premium_critic",
    "make_scalar_critic",
    "make_tanh_normal_actor",
    "orthogonal_init_",
]
