"""firl_torchrl.objectives (see shared/DESIGN.md)."""
