"""Risk measures and distributional-RL mathematics in pure torch (no TorchRL env code)."""

from firl_torchrl._deprecated import moved
from firl_torchrl.risk.cvar import Tail, check_alpha, cvar, rockafellar_uryasev
from firl_torchrl.risk.premium import two_point_cvar, two_point_kappa
from firl_torchrl.risk.quantile import (
    distributional_td_target,
    quantile_huber_loss,
    quantile_levels,
    tail_quantile_levels,
)

__all__ = [
    "Tail",
    "check_alpha",
    "cvar",
    "distributional_td_target",
    "quantile_huber_loss",
    "quantile_levels",
    "rockafellar_uryasev",
    "tail_quantile_levels",
    "two_point_cvar",
    "two_point_kappa",
]

# the exact solvers moved to firl_torchrl.exact (one release of the old path, with a warning)
__getattr__ = moved(
    __name__,
    {
        name: "firl_torchrl.exact"
        for name in (
            "CVaRBellmanOperator",
            "ValueIterationResult",
            "value_iteration",
            "premium_policy_iteration",
            "tabular_kappa",
        )
    },
)
