"""Risk measures and distributional-RL mathematics in pure torch (no TorchRL env code)."""

from firl_torchrl.risk.cvar import Tail, check_alpha, cvar

__all__ = ["Tail", "check_alpha", "cvar"]
