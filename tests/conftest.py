"""Test-session set-up shared by every test module."""

from __future__ import annotations

import os

# Off-screen MuJoCo rendering, never a display (dm_control picks its GL backend at import).
os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

# Tiny tensors everywhere: extra intra-op threads only add contention on a 2-core machine.
torch.set_num_threads(1)
