r"""The lattice model of the seeds' terrain: exact mean- and nested-CVaR-optimal paths.

The seeds' problem picture (shared/DESIGN.md): the goal lies uphill, the direct climb
crosses a steep "high-slip peak", the slip hazard is a physical function of traction demand
and the Finsler cost prices the same steep ground. :func:`terrain_lattice` builds the
:class:`~firl_torchrl.exact.TabularMDP` of a :class:`TerrainLayout`;
:func:`solve_terrain` solves it exactly with the library's solver
(:class:`~firl_torchrl.exact.CVaRBellmanOperator` + :func:`~firl_torchrl.exact.value_iteration`)
under the travel-time discount; :func:`path_report` scores a deterministic policy exactly
(no Monte Carlo: the path is deterministic, only the fall is random). Every modelling choice:

* **Terrain.** ``h(x, y) = grade * y + knoll_height * exp(-|p - knoll_center|^2 /
  (2 knoll_sigma^2))`` (metres; ``x`` across the slope, ``y`` uphill): a uniform slope with a
  Gaussian knoll on the straight line from ``start`` (below) to ``goal`` (uphill).
* **Lattice.** Square cells of side ``cell`` over ``x_range x y_range`` (cell centres from the
  lower bounds), 16 moves (king + knight, :func:`~firl_torchrl.geometry.distance.
  lattice_offsets`); a move off the grid stays in place with reward ``-OFF_GRID`` (never
  optimal). The robot walks the straight edge at constant speed, heading along the edge.
* **Slip hazard** (:mod:`firl_torchrl.geometry.hazard`): gravity's traction demand along and
  across the edge at ``samples`` midpoints, friction-ellipse use
  ``u = sqrt((d_par / mu_along)^2 + (d_perp / mu_lateral)^2)`` (no lateral slip speed: the
  heading is the motion), rate ``lam_max * ramp((u - 1) / slip_width)`` per metre (exactly 0
  at ``u = 0``), move probability ``p = 1 - exp(-sum rate * l / samples)`` with ``l`` the plan
  length. A slip ends the move in the terminal *fallen* state (``fall_states``). The
  **slip region** is where ``u >= 1`` for the heading of the move (with
  ``mu_along = mu_lateral``, where ``|grad h| >= mu``, for every heading).
* **Finsler cost** of a move: :func:`~firl_torchrl.geometry.distance.lattice_edge_costs`
  (``int F`` along the edge, ``F = w_e |d| + w_d (beta + grade_gain [dz]_+ / l) [dz]_+``: the
  grade gain makes steep climbs tack, :func:`~firl_torchrl.geometry.critical_grade`); no
  friction term (``v_perp = 0`` on the lattice).
* **Time and discount.** Constant speed, so a move's time is its 3-D length ``L``; the move is
  discounted by ``gamma ** (L / discount_length)`` (``info["discount"]`` ``[S, A]``): a
  detour costs time. This per-move discount is why :func:`solve_terrain` exists: a
  :class:`TabularMDP`'s own ``solve(gamma)`` takes one scalar ``gamma`` (a fixed time per
  move, under which the study found detours free and the picture gone).
* **Rewards** (reward form). Task (``reward="task"``): ``progress_weight * (d(s) - d(s'))``
  (``d`` the plan distance of the cell centre to the goal) and ``goal_bonus`` on entering a
  goal cell (``d < goal_radius``, terminal, ``success_states``); a fall pays nothing.
  Shaped (``reward="shaped"``): the task reward ``- cost_coef * (F_edge + fall_penalty *
  fall)``, i.e. ``- cost_coef * F_edge`` per move and ``-cost_coef * fall_penalty`` on
  entering the fallen state: the shaping is ``cost_coef`` times the evaluation's episode cost,
  as the continuous task's ``FinslerTransform`` + ``FallCost`` pay it. The entry rewards
  (bonus, fall) are discounted with the move that enters (paid on arrival): ``Q(s, a) =
  r(s, a) + d(s, a) CVaR_alpha[V(S')]`` with ``V(goal) = goal_bonus``, ``V(fallen) =
  -cost_coef * fall_penalty`` (or 0).
* **Episode cost** (the evaluation's, shared/DESIGN.md): ``sum F_edge + fall_penalty * fall``
  (undiscounted).
* **Work and energy** (J/kg). At constant speed the actuator force per unit weight along
  the move is ``f = dz/ds + transport_cost`` (gravity along the 3-D path plus a flat-ground
  cost of transport). **Work** is the DESIGN's ``sum |tau qvel| dt``: ``g int |f| ds``
  (braking downhill costs too). **Energy** is the electrical energy of the motors, the work
  plus Joule heating of the windings, ``g int (|f| + joule f^2) ds`` (copper losses grow
  with the square of the torque; they dominate a legged robot's losses, Seok et al. 2015,
  "Design principles for energy-efficient legged locomotion", IEEE/ASME T-Mech 20(3);
  ``joule`` is the heating power over the mechanical power at ``f = 1``). On a monotone
  slope the work of any path is the climb plus ``transport_cost`` times its length, so a
  detour never saves work; it saves energy when it lowers the force, as tacking does.
* **Horizon.** ``horizon_length`` metres of 3-D travel (``horizon_length / speed`` seconds);
  success within the horizon means reaching the goal before that, without a fall.
  ``info["horizon"]`` is the matching bound in moves for :class:`TabularEnv`.

States: the ``H x W`` cells (row-major, row = ``y``), then the fallen state. ``info``
holds ``xy`` ``[S, 2]``, ``shape``, ``offsets``, ``discount`` / ``finsler`` / ``slip`` /
``umax`` (the largest ``u`` along the move) / ``length`` (plan) / ``length3`` (3-D) /
``climb`` (``sum |dz|``) / ``valid`` ``[S, A]``, ``start_cell``, ``goal_cells``, ``layout``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from firl_torchrl.exact.bellman import CVaRBellmanOperator, ValueIterationResult, value_iteration
from firl_torchrl.exact.mdp import TabularMDP, lattice_fall_mdp, lattice_goal_and_start
from firl_torchrl.geometry.distance import lattice_edge_costs, lattice_offsets
from firl_torchrl.geometry.hazard import (
    friction_utilisation,
    gravity_traction,
    slip_probability,
    slip_rate,
)
from firl_torchrl.risk.cvar import cvar

__all__ = [
    "TerrainLayout",
    "TravelTimeOperator",
    "path_report",
    "policy_value",
    "solve_terrain",
    "straight_policy",
    "terrain_lattice",
    "OBJECTIVES",
]

#: the reward of a move off the grid (it stays in place): never optimal
OFF_GRID = 1.0e3
_G = 9.81
#: the four objectives of the seeds' picture: tag -> (reward, alpha)
OBJECTIVES = {
    "a": ("task", 1.0),
    "b": ("shaped", 1.0),
    "c": ("task", 0.1),
    "d": ("shaped", 0.1),
}


@dataclass(frozen=True)
class TerrainLayout:
    """The seeds' terrain and its lattice model; the defaults are the chosen layout
    (docs/terrain_exact.md: how they were chosen, against the exact optima only).

    Units: metres, seconds, kg-free (rewards and costs are per unit mass where physical).
    See the module docstring for the role of every field.
    """

    # lattice
    cell: float = 0.25
    connectivity: int = 16
    x_range: tuple[float, float] = (-6.0, 6.0)
    y_range: tuple[float, float] = (-0.5, 10.5)
    start: tuple[float, float] = (0.0, 0.0)
    goal: tuple[float, float] = (0.0, 10.0)
    goal_radius: float = 1.0
    samples: int = 8
    # terrain
    grade: float = 0.40
    knoll_height: float = 1.6
    knoll_center: tuple[float, float] = (0.0, 5.0)
    knoll_sigma: float = 1.6
    # slip hazard
    mu_along: float = 0.62
    mu_lateral: float = 0.62
    lam_max: float = 0.02
    slip_width: float = 0.04
    # Finsler cost
    w_energy: float = 1.0
    w_drift: float = 1.0
    beta: float = 1.0
    grade_gain: float = 80.0
    # rewards
    progress_weight: float = 3.0
    goal_bonus: float = 30.0
    cost_coef: float = 0.18
    fall_penalty: float = 30.0
    # time: 0.9975 per 0.05 s env step at 1 m/s (0.9975 ** 5 per 0.25 m), every method's
    gamma: float = 0.9975**5
    discount_length: float = 0.25
    speed: float = 1.0
    horizon_length: float = 100.0
    alpha: float = 0.1
    # energy
    transport_cost: float = 0.1
    joule: float = 1.0

    def __post_init__(self) -> None:
        pos = ("cell", "goal_radius", "knoll_sigma", "mu_along", "mu_lateral", "slip_width")
        pos += ("discount_length", "speed", "horizon_length")
        for name in pos:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"TerrainLayout.{name} must be finite and > 0, got {v!r}.")
        nonneg = ("knoll_height", "lam_max", "w_energy", "w_drift", "beta", "grade_gain")
        nonneg += ("goal_bonus", "cost_coef", "fall_penalty", "transport_cost", "grade", "joule")
        for name in nonneg:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"TerrainLayout.{name} must be finite and >= 0, got {v!r}.")
        if not 0.0 < self.gamma < 1.0:
            raise ValueError(f"TerrainLayout.gamma must lie in (0, 1), got {self.gamma!r}.")
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f"TerrainLayout.alpha must lie in (0, 1], got {self.alpha!r}.")
        if not (isinstance(self.samples, int) and self.samples >= 1):
            raise ValueError(f"TerrainLayout.samples must be an int >= 1, got {self.samples!r}.")
        lattice_offsets(self.connectivity)  # 8 or 16, else a ValueError naming it

    def replace(self, **changes: Any) -> TerrainLayout:
        """A copy with ``changes`` (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    # -- the terrain, analytic ---------------------------------------------------------
    def height(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """``h(x, y)`` (m)."""
        cx, cy = self.knoll_center
        r2 = ((x - cx) ** 2 + (y - cy) ** 2) / (2 * self.knoll_sigma**2)
        return self.grade * y + self.knoll_height * torch.exp(-r2)

    def gradient(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """``grad h`` ``[..., 2]`` (m/m)."""
        cx, cy = self.knoll_center
        s2 = self.knoll_sigma**2
        k = self.knoll_height * torch.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * s2))
        return torch.stack((-k * (x - cx) / s2, self.grade - k * (y - cy) / s2), -1)

    def hessian(
        self, x: torch.Tensor, y: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(h_xx, h_xy, h_yy)`` (1/m): the curvature the continuous env's dynamics need."""
        cx, cy = self.knoll_center
        s2 = self.knoll_sigma**2
        dx, dy = x - cx, y - cy
        k = self.knoll_height * torch.exp(-(dx * dx + dy * dy) / (2 * s2)) / s2
        return k * (dx * dx / s2 - 1.0), k * dx * dy / s2, k * (dy * dy / s2 - 1.0)

    def utilisation(self, x: torch.Tensor, y: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
        """Friction-ellipse use ``u`` at ``(x, y)`` for a heading ``[..., 2]`` (no side slip)."""
        along, lateral = gravity_traction(self.gradient(x, y), heading)
        return friction_utilisation(along, lateral, self.mu_along, self.mu_lateral)

    def path_utilisation(self, xy: torch.Tensor) -> torch.Tensor:
        r"""The friction-ellipse use of a walked path, the lattice's way (no side slip).

        For a plan-view path ``xy`` ``[T, 2]`` (m; e.g. a continuous episode's ``ROOT_POS``
        ``[..., :2]``), segment ``t`` (``xy[t] -> xy[t + 1]``) is scored at its midpoint with
        the heading of the segment, ``u_t = utilisation(m_t, unit(xy[t+1] - xy[t]))``: the
        gravity's demand on the friction ellipse of a robot walking that way, the quantity
        whose ``u >= 1`` is the lattice's slip region (:func:`path_report`'s
        ``enters_slip_region``). Segments shorter than 1 mm (standing) score 0.

        Returns:
            ``[T - 1]`` float tensor (empty for ``T < 2``).

        Examples:
            >>> import torch
            >>> P = TerrainLayout()
            >>> straight = torch.stack((torch.zeros(41), torch.linspace(0, 10, 41)), -1)
            >>> bool((P.path_utilisation(straight) >= 1).any())  # up the fall line: the crescent
            True
        """
        xy = torch.as_tensor(xy, dtype=torch.float64)
        if xy.ndim != 2 or xy.shape[-1] != 2:
            raise ValueError(f"xy must be a [T, 2] plan-view path, got shape {tuple(xy.shape)}.")
        seg = xy[1:] - xy[:-1]
        length = torch.linalg.vector_norm(seg, dim=-1)
        moving = length > 1e-3
        # a standing segment has no heading: score it with any unit vector, then zero it
        heading = torch.where(
            moving.unsqueeze(-1),
            seg / length.clamp_min(1e-12).unsqueeze(-1),
            torch.tensor([0.0, 1.0], dtype=seg.dtype),
        )
        mid = 0.5 * (xy[1:] + xy[:-1])
        u = self.utilisation(mid[:, 0], mid[:, 1], heading)
        return torch.where(moving, u, torch.zeros_like(u))

    def worst_rate(self, x: torch.Tensor, y: torch.Tensor, headings: int = 32) -> torch.Tensor:
        """The largest slip rate over ``headings`` headings (falls / m): the figure's shading."""
        th = torch.arange(headings, dtype=torch.float64) * (2 * math.pi / headings)
        e = torch.stack((th.cos(), th.sin()), -1)
        u = self.utilisation(x[..., None], y[..., None], e)
        return slip_rate(u, self.lam_max, self.slip_width).amax(-1)


def terrain_lattice(layout: TerrainLayout | None = None, reward: str = "shaped") -> TabularMDP:
    r"""The lattice MDP of ``layout`` (module docstring: every modelling choice).

    Args:
        layout: the :class:`TerrainLayout` (default: the chosen layout).
        reward: ``"task"`` (progress + goal bonus) or ``"shaped"`` (task ``- cost_coef F``,
            ``-cost_coef * fall_penalty`` on a fall).

    Returns:
        :class:`~firl_torchrl.exact.TabularMDP`; solve it with :func:`solve_terrain`.

    Examples:
        >>> from firl_torchrl.exact.terrain_lattice import TerrainLayout, terrain_lattice
        >>> mdp = terrain_lattice(TerrainLayout(cell=0.5), reward="task")
        >>> mdp.num_states, mdp.num_actions, mdp.info["shape"]
        (576, 16, (23, 25))
    """
    P = TerrainLayout() if layout is None else layout
    if not isinstance(P, TerrainLayout):
        raise ValueError(f"layout must be a TerrainLayout, got {type(P).__name__}.")
    if reward not in ("task", "shaped"):
        raise ValueError(f"reward must be 'task' or 'shaped', got reward={reward!r}.")
    f64 = torch.float64
    cs, K = float(P.cell), P.samples
    xs = torch.arange(P.x_range[0], P.x_range[1] + 1e-9, cs, dtype=f64)
    ys = torch.arange(P.y_range[0], P.y_range[1] + 1e-9, cs, dtype=f64)
    H, W = len(ys), len(xs)
    C = H * W
    Y, X = torch.meshgrid(ys, xs, indexing="ij")
    Z = P.height(X, Y)
    x0, y0 = X.reshape(-1), Y.reshape(-1)
    offsets = lattice_offsets(P.connectivity)
    A = len(offsets)

    # Finsler edge costs from the project's planner; the action is the displacement
    src, dst, cost = lattice_edge_costs(
        Z,
        cs,
        beta=P.beta,
        grade_gain=P.grade_gain,
        w_energy=P.w_energy,
        w_drift=P.w_drift,
        connectivity=P.connectivity,
        samples=K,
    )
    F = torch.zeros(C, A, dtype=f64)
    nxt = torch.arange(C)[:, None].repeat(1, A)
    valid = torch.zeros(C, A, dtype=torch.bool)
    row, col = src // W, src % W
    drow, dcol = dst // W - row, dst % W - col
    for a, (di, dj) in enumerate(offsets):
        sel = (drow == di) & (dcol == dj)
        F[src[sel], a] = cost[sel]
        nxt[src[sel], a] = dst[sel]
        valid[src[sel], a] = True

    # hazard, 3-D length and climb along each straight edge (analytic terrain)
    di = torch.tensor([o[0] for o in offsets], dtype=f64)
    dj = torch.tensor([o[1] for o in offsets], dtype=f64)
    dx, dy = dj * cs, di * cs  # [A]
    lp = torch.hypot(dx, dy)
    heading = torch.stack((dx / lp, dy / lp), -1)  # [A, 2]
    t = (torch.arange(K, dtype=f64) + 0.5) / K
    xm = x0[:, None, None] + dx[None, :, None] * t  # [C, A, K]
    ym = y0[:, None, None] + dy[None, :, None] * t
    along, lateral = gravity_traction(P.gradient(xm, ym), heading[None, :, None, :])
    u = friction_utilisation(along, lateral, P.mu_along, P.mu_lateral)
    p = slip_probability(slip_rate(u, P.lam_max, P.slip_width), lp[None, :, None] / K)
    tt = torch.linspace(0.0, 1.0, K + 1, dtype=f64)
    zz = P.height(
        x0[:, None, None] + dx[None, :, None] * tt, y0[:, None, None] + dy[None, :, None] * tt
    )
    dz = zz.diff(dim=-1)
    L3 = torch.sqrt((lp[None, :, None] / K) ** 2 + dz**2).sum(-1)
    climb = dz.abs().sum(-1)
    seg3 = torch.sqrt((lp[None, :, None] / K) ** 2 + dz**2)
    f = (dz + P.transport_cost * seg3) / seg3  # actuator force per unit weight, along the move
    work = _G * (f.abs() * seg3).sum(-1)  # |F v| dt per kg
    heat = _G * P.joule * (f * f * seg3).sum(-1)  # Joule heating per kg
    p = torch.where(valid, p, 0.0)
    umax = torch.where(valid, u.amax(-1), 0.0)
    L3 = torch.where(valid, L3, cs)  # off grid: the time of a cell passes
    climb = torch.where(valid, climb, 0.0)
    work = torch.where(valid, work, 0.0)
    heat = torch.where(valid, heat, 0.0)
    plan = torch.where(valid, lp[None].expand(C, A), 0.0)
    disc = P.gamma ** (L3 / P.discount_length)

    xy = torch.stack((x0, y0), -1)
    dist, goal, start_cell = lattice_goal_and_start(xy, P.goal, P.goal_radius, P.start)
    r = P.progress_weight * (dist[:, None] - dist[nxt])
    if reward == "shaped":
        r = r - P.cost_coef * F
    r = torch.where(valid, r, -OFF_GRID)

    info = {
        "shape": (H, W),
        "xs": xs,
        "ys": ys,
        "offsets": offsets,
        "discount": disc,
        "finsler": F,
        "slip": p,
        "umax": umax,
        "length": plan,
        "length3": L3,
        "climb": climb,
        "work": work,
        "energy": work + heat,
        "valid": valid,
        "goal_cells": goal.nonzero().view(-1).tolist(),
        "reward_kind": reward,
        "layout": P,
        "horizon": int(math.ceil(P.horizon_length / cs)),
    }
    return lattice_fall_mdp(
        xy,
        nxt,
        p,
        r,
        goal,
        start_cell,
        P.goal,
        goal_bonus=P.goal_bonus,
        fall_penalty=P.cost_coef * P.fall_penalty if reward == "shaped" else 0.0,
        info=info,
        pad_fill={"discount": P.gamma},
    )


class TravelTimeOperator(CVaRBellmanOperator):
    r"""The nested-CVaR operator of a :class:`TabularMDP` with a per-move discount.

    ``Q(s, a) = c(s, a) + d(s, a) CVaR_alpha[V(S')]`` (cost form, upper tail; ``c = -reward``),
    ``d = mdp.info["discount"]`` ``[S, A]``; a terminal state ``T`` keeps the value
    ``V(T) = -terminal_reward[T]`` (a self-loop of cost ``-terminal_reward[T] (1 - g)`` and
    discount ``g = max d``), so an entry reward is discounted with the move that enters.
    With every ``d = g`` this is the library's ``mdp.operator(g, alpha)`` of the MDP whose
    entry rewards are ``g * terminal_reward`` (a test pins it).

    Built on :meth:`TabularMDP.operator` (same kernel, same terminal self-loops);
    ``self.gamma = max d`` is the contraction modulus. Only the full backup
    (:meth:`q_values`) knows the per-move discount, so :func:`solve_terrain` runs
    :func:`~firl_torchrl.exact.value_iteration` with ``eval_steps=0, extrapolate=False`` (plain
    value iteration: the fixed-policy sweeps and the MacQueen shift assume one scalar
    ``gamma``); :meth:`policy_backup` is the per-move fixed-policy operator.
    """

    def __init__(self, mdp: TabularMDP, alpha: float, discount: torch.Tensor | None = None):
        d = mdp.info["discount"] if discount is None else discount
        d = torch.as_tensor(d, dtype=torch.float64)
        if d.shape != (mdp.num_states, mdp.num_actions) or not ((d > 0) & (d < 1)).all():
            raise ValueError(
                f"discount must be an [S, A] = [{mdp.num_states}, {mdp.num_actions}] tensor in "
                "(0, 1) (gamma ** (length / discount_length))."
            )
        g = float(d.max())
        base = mdp.operator(g, alpha)
        cost = base.cost.clone()
        cost[mdp.terminal] = cost[mdp.terminal] * g  # V(T) = -terminal_reward[T]
        super().__init__((base.next_states, base.probs), cost, g, alpha)
        d = d.clone()
        d[mdp.terminal] = g
        self.discount = d.to(self.dtype)

    def q_values(self, V: torch.Tensor) -> torch.Tensor:
        risk = cvar(self.next_values(V), self.alpha, tail="upper", dim=-1, weights=self.probs)
        return self.cost + self.discount * risk

    def policy_backup(self, V: torch.Tensor, policy: torch.Tensor) -> torch.Tensor:
        V = self._check_value(V)
        pol = policy.long().view(-1, 1)
        rows = torch.arange(self.num_states)
        ns, pr = self.next_states[rows, pol[:, 0]], self.probs[rows, pol[:, 0]]
        nxt = V.index_select(0, ns.view(-1)).view(ns.shape)
        risk = cvar(nxt, self.alpha, tail="upper", dim=-1, weights=pr)
        return self.cost.gather(1, pol)[:, 0] + self.discount.gather(1, pol)[:, 0] * risk

    def _policy_backup(self, *args: Any) -> torch.Tensor:
        raise NotImplementedError(
            "TravelTimeOperator has a per-move discount: run value_iteration with eval_steps=0 "
            "and extrapolate=False (solve_terrain does)."
        )


def solve_terrain(
    mdp: TabularMDP, alpha: float, *, tol: float = 1e-9, max_iters: int = 50_000, V0=None
) -> ValueIterationResult:
    """Exact nested-CVaR_alpha (``alpha = 1``: mean) optimum of a :func:`terrain_lattice` MDP
    under its travel-time discount (:class:`TravelTimeOperator`, plain value iteration).

    Returns the solver's **cost-form** result (the reward-form value is ``-result.value``).
    ``V0`` defaults to zeros with the terminal states at their exact values
    ``-terminal_reward`` (from zeros their self-loops would converge only like ``g^k``).
    """
    op = TravelTimeOperator(mdp, alpha)
    if V0 is None:
        V0 = torch.where(mdp.terminal, -mdp.terminal_reward, 0.0)
    return value_iteration(op, V0, tol=tol, max_iters=max_iters, eval_steps=0, extrapolate=False)


def policy_value(
    mdp: TabularMDP, alpha: float, policy: Any, *, tol: float = 1e-10, max_iters: int = 200_000
) -> torch.Tensor:
    r"""Exact reward-form nested-CVaR_alpha value ``V^pi`` ``[S]`` of a deterministic policy
    under the travel-time discount (``alpha = 1``: the mean).

    ``V(s) = r(s, pi(s)) + d(s, pi(s)) CVaR_alpha[V(S') | s, pi(s)]`` (lower tail), the
    fixed point of :meth:`TravelTimeOperator.policy_backup` by plain iteration (a
    ``max d``-contraction). Standing still is worth exactly 0 under every objective of
    :data:`OBJECTIVES` (no progress, ``F(0) = 0``, no hazard at rest), so ``V^pi(start)`` is
    a policy's margin over standing still.

    Raises:
        RuntimeError: no convergence within ``max_iters`` sweeps.
    """
    op = TravelTimeOperator(mdp, alpha)
    pi = mdp.policy_matrix(policy).argmax(-1)
    V = torch.where(mdp.terminal, -mdp.terminal_reward, 0.0).to(op.dtype)
    for _ in range(max_iters):
        Vn = torch.where(mdp.terminal, V, op.policy_backup(V, pi))
        if (Vn - V).abs().max() < tol:
            return -Vn
        V = Vn
    raise RuntimeError(f"policy_value: no convergence within max_iters={max_iters} sweeps.")


def straight_policy(mdp: TabularMDP) -> torch.Tensor:
    """The deterministic policy that heads straight for the goal ``[S]``: from every cell the
    valid move whose direction is closest to the goal's (ties: the shorter move). The
    nearest trap of a shaped learner besides standing still (docs/terrain_exact.md)."""
    P: TerrainLayout = mdp.info["layout"]
    off = torch.tensor(mdp.info["offsets"], dtype=torch.float64)  # (row = y, col = x)
    mv = torch.stack((off[:, 1], off[:, 0]), -1) * P.cell  # [A, 2] (dx, dy)
    to_goal = torch.tensor(P.goal, dtype=torch.float64) - mdp.info["xy"]  # [S, 2]
    cos = (to_goal @ mv.T) / (to_goal.norm(dim=-1, keepdim=True).clamp_min(1e-12) * mv.norm(dim=-1))
    score = torch.where(mdp.info["valid"], cos - 1e-9 * mv.norm(dim=-1), -10.0)
    return torch.nan_to_num(score, nan=-10.0).argmax(-1)


def _switchbacks(x: np.ndarray) -> int:
    s = np.sign(np.diff(x))
    s = s[s != 0]
    return int((np.diff(s) != 0).sum())


def path_report(mdp: TabularMDP, policy: Any, alpha: float | None = None) -> dict[str, Any]:
    r"""Exact scores of a deterministic policy on a :func:`terrain_lattice` MDP.

    The path from the start cell is deterministic (the most likely successor of every move is
    the next cell: every move's slip probability is below 1/2); only the fall is random, so
    the episode's distribution has one atom per move (a fall at the end of that move) plus the
    end of the path (goal reached, or the horizon). Exact, from that distribution:
    ``p_fall`` and ``success`` within the horizon, the static ``CVaR_alpha`` of the episode
    cost ``sum F + fall_penalty * fall`` (upper tail) and of the discounted task and shaped
    returns (lower tail), their means, the expected energy (J/kg), and the path's plan length,
    Finsler cost, switchbacks (sign changes of the motion across the slope), largest ``u`` and
    whether it enters the slip region (``u >= 1`` on a move).
    """
    P: TerrainLayout = mdp.info["layout"]
    alpha = P.alpha if alpha is None else alpha
    pi = mdp.policy_matrix(policy).argmax(-1)
    if (mdp.info["slip"] >= 0.5).any():
        raise ValueError("a move slips with probability >= 1/2: the path is not the likely one.")
    path = mdp.most_likely_path(pi, horizon=mdp.info["horizon"] * 4)
    info = mdp.info
    steps = []
    travelled = 0.0
    for s in path[:-1]:
        a = int(pi[s])
        if travelled + float(info["length3"][s, a]) > P.horizon_length + 1e-9:
            break
        travelled += float(info["length3"][s, a])
        steps.append((s, a))
    cells = [path[0]] + [int(mdp.next_states[s, a, 0]) for s, a in steps]
    reached = bool(mdp.success_states[cells[-1]])
    idx = torch.tensor([s for s, _ in steps], dtype=torch.long)
    act = torch.tensor([a for _, a in steps], dtype=torch.long)

    def col(name: str) -> torch.Tensor:
        return info[name][idx, act]

    pf, dc, Fe = col("slip"), col("discount"), col("finsler")
    xy = info["xy"]
    gx, gy = P.goal
    d = torch.hypot(xy[:, 0] - gx, xy[:, 1] - gy)
    prog = P.progress_weight * (d[idx] - d[torch.tensor(cells[1:], dtype=torch.long)])
    energy, work = col("energy"), col("work")
    disc_after = torch.cumprod(dc, 0)
    disc_before = torch.cat((torch.ones(1, dtype=torch.float64), disc_after[:-1]))
    surv_after = torch.cumprod(1 - pf, 0)
    surv_before = torch.cat((torch.ones(1, dtype=torch.float64), surv_after[:-1]))
    probs = torch.cat((surv_before * pf, surv_after[-1:]))  # fall at move t, or the end
    out: dict[str, Any] = {}
    for name, rr, vfall in (
        ("task", prog, 0.0),
        ("shaped", prog - P.cost_coef * Fe, -P.cost_coef * P.fall_penalty),
    ):
        cum = torch.cumsum(disc_before * rr, 0)
        end = cum[-1] + (disc_after[-1] * P.goal_bonus if reached else 0.0)
        atoms = torch.cat((cum + disc_after * vfall, end.view(1)))
        out[f"{name}_mean"] = float((atoms * probs).sum())
        out[f"{name}_cvar"] = float(cvar(atoms, alpha, tail="lower", weights=probs))
    cF = torch.cumsum(Fe, 0)
    cost_atoms = torch.cat((cF + P.fall_penalty, cF[-1:]))
    cE, cW = torch.cumsum(energy, 0), torch.cumsum(work, 0)
    out.update(
        cost_mean=float((cost_atoms * probs).sum()),
        cost_cvar=float(cvar(cost_atoms, alpha, tail="upper", weights=probs)),
        p_fall=float(1 - surv_after[-1]),
        success=float(surv_after[-1]) if reached else 0.0,
        reached=reached,
        energy=float((torch.cat((cE, cE[-1:])) * probs).sum()),
        work=float((torch.cat((cW, cW[-1:])) * probs).sum()),
        finsler=float(Fe.sum()),
        length=float(col("length").sum()),
        length3=travelled,
        moves=len(steps),
        switchbacks=_switchbacks(xy[cells, 0].numpy()),
        umax=float(col("umax").max()),
        enters_slip_region=bool((col("umax") >= 1.0).any()),
        max_abs_x=float(xy[cells, 0].abs().max()),
        cells=cells,
    )
    return out
