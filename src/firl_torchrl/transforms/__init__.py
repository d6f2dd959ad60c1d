"""TorchRL transforms of firl-torchrl."""

from firl_torchrl.transforms.energy import EnergyMeter
from firl_torchrl.transforms.finsler import FinslerTransform
from firl_torchrl.transforms.kinematics import MujocoKinematics, mujoco_handles

__all__ = ["EnergyMeter", "FinslerTransform", "MujocoKinematics", "mujoco_handles"]
