"""Exact ground truth: finite MDPs and their exact solvers (pure torch, no TorchRL).

- :mod:`~firl_torchrl.exact.bellman`: the nested-CVaR Bellman operator and value iteration
  (:class:`CVaRBellmanOperator`, :func:`value_iteration`), in cost form;
- :mod:`~firl_torchrl.exact.mdp`: :class:`TabularMDP` (reward form) with ``solve``,
  ``operator``, ``nested_value`` and ``evaluate``, and small example MDPs;
- :mod:`~firl_torchrl.exact.premium`: the exact risk premium of a tabular model and policy
  iteration on ``r + kappa``;
- :mod:`~firl_torchrl.exact.terrain_lattice` and :mod:`~firl_torchrl.exact.directional_lattice`:
  the lattice models of the two DirectionalTerrain layouts, their exact optima and paths.

:class:`~firl_torchrl.envs.tabular.TabularEnv` (``firl_torchrl.envs``) simulates a
:class:`TabularMDP` as a TorchRL env.
"""

from firl_torchrl.exact.bellman import CVaRBellmanOperator, ValueIterationResult, value_iteration
from firl_torchrl.exact.mdp import (
    TabularMDP,
    corridor,
    lattice_fall_mdp,
    lattice_goal_and_start,
    three_state_example,
)
from firl_torchrl.exact.premium import (
    premium_policy_evaluation,
    premium_policy_iteration,
    tabular_kappa,
    tabular_one_step,
)

__all__ = [
    "CVaRBellmanOperator",
    "TabularMDP",
    "ValueIterationResult",
    "corridor",
    "lattice_fall_mdp",
    "lattice_goal_and_start",
    "premium_policy_evaluation",
    "premium_policy_iteration",
    "tabular_kappa",
    "tabular_one_step",
    "three_state_example",
    "value_iteration",
]
