"""A flat, frictionless, calm DirectionalTerrain whose episodes have hand-computable answers.

A constant force F on a bead of mass M gives ``v_k = k F dt / M`` (semi-implicit Euler).
Shared by the EnergyMeter and evaluation tests.
"""

from __future__ import annotations

G = 9.81
F, M, DT = 2.0, 1.0, 0.05
FLAT = dict(
    wind=0.0,
    gust_std=0.0,
    start_noise=0.0,
    slip_prob=0.0,
    slope_deg=0.0,
    steep_deg=0.0,
    drag=0.0,
    mass=M,
    max_force=F,
    dt=DT,
)
