"""Pure-torch geometry of the FiRL cost: Finsler cost terms and the induced quasi-metric."""

from firl_torchrl.geometry.cost import (
    FinslerCost,
    SlopeBeta,
    check_finite,
    check_mass_matrix,
    drift_cost,
    energy_cost,
    finsler_cost,
    friction_cost,
    motion_grade,
)
from firl_torchrl.geometry.distance import (
    LatticeDistance,
    critical_grade,
    finsler_distance,
    lattice_edge_costs,
    terrain_finsler_cost,
)
from firl_torchrl.geometry.hazard import (
    friction_utilisation,
    gravity_traction,
    slip_hazard,
    slip_probability,
    slip_rate,
)

__all__ = [
    "LatticeDistance",
    "critical_grade",
    "finsler_distance",
    "lattice_edge_costs",
    "terrain_finsler_cost",
    "FinslerCost",
    "SlopeBeta",
    "check_finite",
    "check_mass_matrix",
    "drift_cost",
    "energy_cost",
    "finsler_cost",
    "friction_cost",
    "motion_grade",
    "friction_utilisation",
    "gravity_traction",
    "slip_hazard",
    "slip_probability",
    "slip_rate",
]
