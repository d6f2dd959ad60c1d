"""firl_torchrl.objectives: the value estimators and the risk-sensitive losses.

See shared/DESIGN.md. The value estimators live in :mod:`firl_torchrl.objectives.value` on
one base class: :class:`NestedCVaR` (the nested-CVaR actor-critic's estimator, the default of
the risk losses), :class:`CVaRGAE` (GAE on a return-distribution critic) and
:class:`RiskPremiumGAE` (GAE on ``r + kappa``), registered in TorchRL's value-estimator
registry under :class:`RiskValueEstimators` (aliases ``"nestedcvar"``, ``"cvargae"``).
The clipped-PPO losses share :mod:`firl_torchrl.objectives.ppo`.
"""

from firl_torchrl.objectives.cppo import CVaRConstraintHook, CVaRPPOLoss, trajectory_returns
from firl_torchrl.objectives.hooks import BatchHook, batch_hooks, run_batch_hooks
from firl_torchrl.objectives.losses import FiRLLoss, QuantileCriticLoss
from firl_torchrl.objectives.nested import nested_cvar_advantage
from firl_torchrl.objectives.premium import (
    EventReplayHook,
    ForeachSoftUpdate,
    HeadEpochsHook,
    ReservoirWriter,
    RiskPremiumLoss,
    event_bce,
    premium_head_loss,
)
from firl_torchrl.objectives.value import CVaRGAE, NestedCVaR, RiskPremiumGAE, RiskValueEstimators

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
    "ForeachSoftUpdate",
    "HeadEpochsHook",
    "ReservoirWriter",
    "RiskPremiumLoss",
    "RiskValueEstimators",
    "batch_hooks",
    "nested_cvar_advantage",
    "event_bce",
    "premium_head_loss",
    "run_batch_hooks",
    "trajectory_returns",
]
