"""firl_torchrl.objectives: the value estimators and the risk-sensitive losses.

See shared/DESIGN.md. The value estimators live in :mod:`firl_torchrl.objectives.value` on
one base class: :class:`NestedCVaR` (the nested-CVaR actor-critic's estimator, the default of
the risk losses), :class:`CVaRGAE` (GAE on a return-distribution critic) and
:class:`RiskPremiumGAE` (GAE on ``r + kappa``), registered in TorchRL's value-estimator
registry under :class:`RiskValueEstimators` (aliases ``"nestedcvar"``, ``"cvargae"``).
The losses: :class:`FiRLLoss` (``method=firl``: PPO on GAE of ``r + kappa``, the event head),
:class:`FiRLNestedLoss` (``method=firl_nested`` and ``dist_ppo``: the one-step nested learner),
:class:`CVaRPPOLoss`, :class:`QuantileCriticLoss`; the clipped-PPO ones share
:mod:`firl_torchrl.objectives.ppo`.
"""

from firl_torchrl._deprecated import renamed
from firl_torchrl.objectives.cppo import CVaRConstraintHook, CVaRPPOLoss, trajectory_returns
from firl_torchrl.objectives.hooks import BatchHook, batch_hooks, run_batch_hooks
from firl_torchrl.objectives.losses import FiRLNestedLoss, QuantileCriticLoss
from firl_torchrl.objectives.nested import nested_cvar_advantage
from firl_torchrl.objectives.premium import (
    EventReplayHook,
    FiRLLoss,
    ForeachSoftUpdate,
    HeadEpochsHook,
    ReservoirWriter,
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
    "FiRLNestedLoss",
    "NestedCVaR",
    "QuantileCriticLoss",
    "RiskPremiumGAE",
    "EventReplayHook",
    "ForeachSoftUpdate",
    "HeadEpochsHook",
    "ReservoirWriter",
    "RiskValueEstimators",
    "batch_hooks",
    "nested_cvar_advantage",
    "event_bce",
    "premium_head_loss",
    "run_batch_hooks",
    "trajectory_returns",
]

__getattr__ = renamed(__name__, {"RiskPremiumLoss": f"{__name__}.FiRLLoss"})
