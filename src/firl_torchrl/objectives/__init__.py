"""firl_torchrl.objectives: the CVaR value estimator and the risk-sensitive losses.

See shared/DESIGN.md. :class:`NestedCVaR` (the nested-CVaR actor-critic's estimator, the
default of the risk losses) and :class:`CVaRGAE` (GAE on a return-distribution critic) are
registered in TorchRL's value-estimator registry under :attr:`RiskValueEstimators.NestedCVaR`
/ :attr:`RiskValueEstimators.CVaRGAE` (aliases ``"nestedcvar"`` / ``"cvargae"``).
"""

from firl_torchrl.objectives.cppo import CVaRConstraintHook, CVaRPPOLoss, trajectory_returns
from firl_torchrl.objectives.hooks import BatchHook, batch_hooks, run_batch_hooks
from firl_torchrl.objectives.losses import FiRLLoss, QuantileCriticLoss
from firl_torchrl.objectives.nested import NestedCVaR, nested_cvar_advantage
from firl_torchrl.objectives.premium import (
    EventReplayHook,
    RiskPremiumGAE,
    RiskPremiumLoss,
    event_bce,
    premium_head_loss,
)
from firl_torchrl.objectives.value import CVaRGAE, RiskValueEstimators

__all__ = [
    "BatchHook",
    "CVaRConstraintHook",
    "CVaRGAE",
    "CVaRPPOLoss",
    "FiRLLoss",
    "NestedCVaR",
    "QuantileCriticLoss",
    "RiskPremiumGAE",
    "EventReplayHook",
    "RiskPremiumLoss",
    "RiskValueEstimators",
    "batch_hooks",
    "nested_cvar_advantage",
    "event_bce",
    "premium_head_loss",
    "run_batch_hooks",
    "trajectory_returns",
]
