"""firl_torchrl.evaluation (see shared/DESIGN.md)."""
