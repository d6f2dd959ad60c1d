"""Risk measures and distributional-RL mathematics in pure torch (no TorchRL env code)."""

from firl_torchrl.risk.cvar import Tail, check_alpha, cvar, rockafellar_uryasev
from firl_torchrl.risk.premium import (
    premium_policy_iteration,
    tabular_kappa,
    two_point_cvar,
    two_point_kappa,
)
from firl_torchrl.risk.quantile import (
    distributional_td_target,
    quantile_huber_loss,
    quantile_levels,
    tail_quantile_levels,
)
from firl_torchrl.risk.tabular import CVaRBellmanOperator, ValueIterationResult, value_iteration

__all__ = [
    "CVaRBellmanOperator",
    "ValueIterationResult",
    "value_iteration",
    "Tail",
    "check_alpha",
    "cvar",
    "distributional_td_target",
    "quantile_huber_loss",
    "quantile_levels",
    "rockafellar_uryasev",
    "tail_quantile_levels",
    "premium_policy_iteration",
    "tabular_kappa",
    "two_point_cvar",
    "two_point_kappa",
]
