"""firl_torchrl.modules (see shared/DESIGN.md)."""
