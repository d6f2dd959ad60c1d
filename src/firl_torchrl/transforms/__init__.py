"""TorchRL transforms of firl-torchrl."""

from firl_torchrl.transforms.energy import EnergyMeter
from firl_torchrl.transforms.fall import FallCost
from firl_torchrl.transforms.finsler import FinslerTransform, auto_reward_coef
from firl_torchrl.transforms.kinematics import MujocoKinematics, mujoco_handles

__all__ = [
    "EnergyMeter",
    "FallCost",
    "FinslerTransform",
    "MujocoKinematics",
    "auto_reward_coef",
    "mujoco_handles",
]
