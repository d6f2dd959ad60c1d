"""firl_torchrl.objectives: the CVaR value estimator and the risk-sensitive losses.

See shared/DESIGN.md. :class:`CVaRGAE` is registered in TorchRL's value-estimator registry
under :attr:`RiskValueEstimators.CVaRGAE` (alias ``"cvargae"``).
"""

from firl_torchrl.objectives.cppo import CVaRPPOLoss, trajectory_returns
from firl_torchrl.objectives.losses import FiRLLoss, QuantileCriticLoss
from firl_torchrl.objectives.value import CVaRGAE, RiskValueEstimators

__all__ = [
    "CVaRGAE",
    "CVaRPPOLoss",
    "FiRLLoss",
    "QuantileCriticLoss",
    "RiskValueEstimators",
    "trajectory_returns",
]
