"""firl_torchrl.recipes (see shared/DESIGN.md)."""
