"""firl_torchrl.modules: the quantile critic and actor builders (TensorDictModules).

See shared/DESIGN.md. The critic writes ``"state_value_quantiles"`` ``[..., K]``; the actors
are :class:`~torchrl.modules.ProbabilisticActor` instances that write ``"action"`` and its
log-probability.
"""

from firl_torchrl.modules.actors import make_categorical_actor, make_tanh_normal_actor
from firl_torchrl.modules.critics import (
    STATE_ACTION_MEAN,
    STATE_VALUE,
    STATE_VALUE_QUANTILES,
    VALUE_TARGET_QUANTILES,
    NestedCVaRQCritic,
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
