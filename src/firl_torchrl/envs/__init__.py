"""firl_torchrl.envs (see shared/DESIGN.md)."""
