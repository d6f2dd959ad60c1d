r"""A lattice model of :class:`~firl_torchrl.envs.directional.DirectionalTerrain` as a
:class:`~firl_torchrl.exact.TabularMDP`: exact mean- and nested-CVaR-optimal paths.

:func:`directional_lattice` discretises the plan ``(x, y)`` into square cells of side
``cell`` and gives the robot 8 (king) or 16 (king + knight) moves to neighbouring cells. Every
modelling choice, and why:

* **Same terrain.** The height field ``h(y)``, its slope ``h'`` and curvature ``h''`` are the
  env's own: both read a :class:`~firl_torchrl.geometry.terrain.DirectionalLayout` built
  from the same layout arguments (:meth:`~firl_torchrl.geometry.terrain.DirectionalLayout.height`
  / :meth:`~firl_torchrl.geometry.terrain.DirectionalLayout.gradient`).
* **Time and discount.** Every move lasts the same time ``T = cell / speed`` (``k = T / dt``
  env steps, not necessarily an integer), so the move's plan velocity is its displacement
  over ``T``: ``speed`` per axis on a straight move, ``(speed, speed)`` on a diagonal. This is
  the continuous robot's own actuator geometry: its force limits are per axis
  (``|a_x|, |a_y| <= 1``), so moving sideways costs it no forward speed. The discount per move
  is ``gamma_env ** k`` (``info["gamma"]``; ``0.99`` per env step), a single number, so
  :meth:`TabularMDP.solve` and a TorchRL value estimator with a scalar ``gamma`` see the
  same MDP. The robot is assumed to move at the steady velocity of each move (no
  acceleration phases, no heading lag at turns).
* **Speed.** With ``reach = 1`` every move runs at ``speed`` per axis. With ``reach = R``
  a move may span up to ``R`` cells per axis in the same ``T``: the robot then chooses its
  speed too, ``j * speed`` per axis for ``j <= R``, within its force limits. The nested
  CVaR is taken once per move, so a model's risk also depends on how many env steps a move
  lasts (``k``): its slip chance over ``k`` steps is one draw, where a learner that decides
  every step takes ``k`` nested CVaRs of one step each.
* **Feasibility and control cost.** The steady force of a move follows the env's equations
  of motion with zero acceleration: ``F_x = drag v_x - W_x``,
  ``F_y = drag (1 + h'^2) v_y + m h' (h'' v_y^2 + g) - W_y`` (``W`` the mean wind). The action
  is ``a = F / max_force``; a move whose action leaves ``[-1, 1]`` on either axis at any of
  ``samples`` points along the edge is infeasible: it leaves the robot in its cell (the time
  passes, the holding force ``a_hold`` is paid). So is a move off the grid. The control cost
  of a move is ``ctrl_cost_weight * k * mean |a|^2`` over the edge (the env's per-step
  ``ctrl_cost_weight ||a||^2``).
* **Wind.** The mean wind force enters the force balance above (an uphill wind helps to
  climb); the move itself is not displaced. The gusts (zero-mean OU, ``gust_std`` 0.5 N
  against ``max_force`` 6 N) are taken to be compensated by the tracking policy: this adds
  ``ctrl_cost_weight * 2 gust_std^2 / max_force^2`` (1.4e-4 with the defaults) per step to
  the expected control cost, which is included, and no displacement (a gust of 0.5 N moves
  the robot, drag-damped, by about 0.1 m within its correlation time, under half a cell).
* **Slip.** A move whose straight edge spends a fraction ``f`` of its length inside the slip
  disc (computed exactly, segment against circle) slips with probability
  ``1 - (1 - slip_prob) ** (f k)``: the env's per-step ``slip_prob`` over the ``f k`` steps
  spent inside. A slip ends the move in the terminal *fallen* state (``fall_states``): the
  move's reward is paid, then ``-fall_penalty`` (entry reward of the fallen state; default 0
  like the recipes' default ``task.fall_cost: false``; the recipes' ``fall_cost: true``
  corresponds to ``fall_penalty = cost_coef / dt * task.fall_penalty = 4``).
* **Task reward** of a move: ``progress_weight * (d(s) - d(s'))`` (``d`` the plan distance of
  the cell centre to the goal, as in the env), minus its control cost; entering a goal cell
  (``d < goal_radius``, terminal, ``success_states``) pays ``goal_bonus`` (entry reward). The
  rewards of a move are summed over its ``k`` steps, not discounted within the move.
* **Shaped reward** (``reward="shaped"``): the task reward minus the recipes' Finsler
  shaping, ``cost_coef`` times the per-step ``F`` summed over the move's ``k`` steps, which is
  ``cost_coef / dt * int F dt`` (the recipes apply ``reward_coef * F`` per step, not ``* dt``).
  ``F`` is 1-homogeneous, so ``int F dt`` over the edge does not depend on the speed:
  energy ``w_energy sqrt(m) L_3d`` (``sqrt(v^T M v)`` with ``M = m diag(1, 1 + h'^2)`` is
  ``sqrt(m)`` times the surface speed), drift ``w_drift int beta(y) [dy]_+ sqrt(1 + h'^2)``
  (the env's ``up . v`` is the uphill surface speed ``v_y sqrt(1 + h'^2)``), friction 0 (the
  heading follows a straight edge). ``beta`` is a number or a
  :class:`~firl_torchrl.geometry.SlopeBeta` (``base + gain * atan(h')``). Integrals use
  ``samples`` midpoints.
* **Start and horizon.** The episode starts in the cell nearest to ``start`` (the env's
  ``start_noise`` is not modelled). ``info["horizon"] = floor(horizon / k)`` moves: the moves
  that fit in the env's ``horizon`` steps (``TabularEnv``'s truncation and
  :meth:`TabularMDP.evaluate`; the solver itself is infinite-horizon and discounted).

States: the ``H x W`` cells (row-major, row = ``y``), then the fallen state. ``info`` holds
``xy`` ``[S, 2]`` (cell centres, NaN for the fallen state), ``shape`` ``(H, W)``, ``offsets``
(the ``(d_row, d_col)`` of each action), ``gamma``, ``steps_per_move``, ``horizon``,
``start_cell``, ``finsler`` ``[S, A]`` (``int F dt`` of each move), ``length`` ``[S, A]``
(plan length), ``slip`` ``[S, A]``, ``feasible`` ``[S, A]``, ``ctrl`` ``[S, A]`` (control cost),
``layout`` (the env arguments used). Features are ``(x, y, goal_x - x, goal_y - y)``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch

from firl_torchrl.exact.mdp import TabularMDP, lattice_fall_mdp, lattice_goal_and_start
from firl_torchrl.geometry.cost import SlopeBeta
from firl_torchrl.geometry.distance import lattice_offsets
from firl_torchrl.geometry.terrain import DirectionalLayout, xy_pair

__all__ = ["directional_lattice", "CONTOUR_FINSLER", "CONTOUR_COST_COEF"]

_GRAVITY = 9.81
#: the Finsler weights of the recipes' DirectionalTerrain-contour task config
CONTOUR_FINSLER = {"w_energy": 1.0, "w_drift": 1.0, "w_friction": 1.0, "beta": 1.0, "lam": 1.0}
#: the recipes' ``task.cost_coef`` of DirectionalTerrain-contour
CONTOUR_COST_COEF = 0.02


def _segment_disc_fraction(x0, y0, dx, dy, cx, cy, r):
    """Fraction of each segment ``p0 + t d, t in [0, 1]`` that lies inside the disc."""
    fx, fy = x0 - cx, y0 - cy
    a = dx * dx + dy * dy
    b = 2.0 * (fx * dx + fy * dy)
    c = fx * fx + fy * fy - r * r
    disc = b * b - 4.0 * a * c
    sq = torch.sqrt(disc.clamp_min(0.0))
    t1 = (-b - sq) / (2.0 * a)
    t2 = (-b + sq) / (2.0 * a)
    frac = (t2.clamp(0.0, 1.0) - t1.clamp(0.0, 1.0)).clamp_min(0.0)
    return torch.where(disc > 0, frac, torch.zeros_like(frac))


def directional_lattice(
    cell: float = 0.25,
    connectivity: int = 8,
    reward: str = "shaped",
    speed: float = 2.0,
    *,
    x_range: Sequence[float] = (-1.0, 9.0),
    y_range: Sequence[float] = (-3.0, 2.0),
    gamma_env: float = 0.99,
    cost_coef: float = CONTOUR_COST_COEF,
    finsler: Mapping[str, Any] | None = None,
    fall_penalty: float = 0.0,
    samples: int = 16,
    reach: int = 1,
    slope_deg: float = 12.0,
    wind: float | Sequence[float] = 0.5,
    **layout: Any,
) -> TabularMDP:
    r"""The lattice MDP of DirectionalTerrain (module docstring: every modelling choice).

    Args:
        cell: cell side (m).
        connectivity: ``8`` (king moves) or ``16`` (plus knight moves).
        reward: ``"task"`` (the env's reward) or ``"shaped"`` (minus the recipes' Finsler
            shaping).
        speed: plan speed per axis of a move (m/s); a move lasts ``cell / speed`` seconds.
        x_range, y_range: the plan extent of the grid (m; cell centres from the lower bound).
        gamma_env: discount per env step; the MDP's discount per move is
            ``info["gamma"] = gamma_env ** (cell / (speed dt))``.
        cost_coef: the shaping coefficient (the recipes' ``task.cost_coef``).
        finsler: Finsler weights ``w_energy, w_drift, w_friction, beta, lam`` (default: the
            task config's, :data:`CONTOUR_FINSLER`); ``beta`` a number or a ``SlopeBeta``.
        fall_penalty: reward subtracted on a slip (entry reward of the fallen state).
        samples: integration points per edge.
        reach: with ``R > 1`` (``connectivity=8``), every move of up to ``R`` cells per axis
            (:func:`~firl_torchrl.geometry.distance.lattice_offsets`); every move still lasts
            ``T = cell / speed``, so the robot also chooses its speed per axis among
            ``speed, 2 speed, ..., R speed`` (each move's force limits decide which are
            feasible). ``1`` (default): one cell per move, one speed.
        slope_deg, wind, **layout: DirectionalTerrain's layout / physics / reward arguments
            (``slip_center``, ``slip_radius``, ``slip_prob``, ``goal``, ``start``, ``dt``,
            ``horizon``, ``max_force``, ...); unknown names raise a ``TypeError`` from
            :class:`~firl_torchrl.geometry.terrain.DirectionalLayout`.

    Returns:
        :class:`~firl_torchrl.exact.TabularMDP`.

    Examples:
        >>> from firl_torchrl.exact.directional_lattice import directional_lattice
        >>> mdp = directional_lattice(cell=0.5)
        >>> mdp.num_actions, round(mdp.info["gamma"], 4), mdp.info["horizon"]
        (8, 0.951, 40)
    """
    if reward not in ("task", "shaped"):
        raise ValueError(f"reward must be 'task' or 'shaped', got reward={reward!r}.")
    for name, value in (("cell", cell), ("speed", speed)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name} must be a positive number, got {name}={value!r}.")
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, got {name}={value!r}.")
    if not (isinstance(gamma_env, (int, float)) and 0.0 < gamma_env < 1.0):
        raise ValueError(f"gamma_env must lie in (0, 1), got gamma_env={gamma_env!r}.")
    if not (isinstance(cost_coef, (int, float)) and math.isfinite(cost_coef) and cost_coef >= 0):
        raise ValueError(f"cost_coef must be a finite number >= 0, got cost_coef={cost_coef!r}.")
    if not (isinstance(fall_penalty, (int, float)) and math.isfinite(fall_penalty)):
        raise ValueError(f"fall_penalty must be a finite number, got {fall_penalty!r}.")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ValueError(f"samples must be an int >= 1, got samples={samples!r}.")
    offsets = lattice_offsets(connectivity, reach)
    (x_lo, x_hi), (y_lo, y_hi) = (
        xy_pair("x_range", x_range, False),
        xy_pair("y_range", y_range, False),
    )
    if not (x_hi > x_lo and y_hi > y_lo):
        raise ValueError(f"x_range and y_range must be increasing, got {x_range}, {y_range}.")
    weights = dict(CONTOUR_FINSLER if finsler is None else finsler)
    unknown = set(weights) - set(CONTOUR_FINSLER)
    if unknown:
        raise ValueError(
            f"finsler has unknown keys {sorted(unknown)}; valid: {sorted(CONTOUR_FINSLER)}."
        )
    w_e = float(weights.get("w_energy", 1.0))
    w_d = float(weights.get("w_drift", 1.0))
    beta = weights.get("beta", 1.0)
    if not isinstance(beta, (int, float, SlopeBeta)):
        raise ValueError(f"finsler['beta'] must be a number or a SlopeBeta, got {beta!r}.")

    # the env's own layout object: the same terrain, forces and wind as the env built from
    # these arguments (geometry/terrain.py; both rooms read it)
    terrain = DirectionalLayout(slope_deg=slope_deg, wind=wind, **layout)
    dt = terrain.dt
    k = cell / (speed * dt)  # env steps per move
    m, fmax, drag = terrain.mass, terrain.max_force, terrain.drag
    wx, wy = terrain.wind
    ctrl_w = terrain.ctrl_cost_weight

    xs = torch.arange(x_lo, x_hi + 1e-9, cell, dtype=torch.float64)
    ys = torch.arange(y_lo, y_hi + 1e-9, cell, dtype=torch.float64)
    H, W = len(ys), len(xs)
    C = H * W
    Y, X = torch.meshgrid(ys, xs, indexing="ij")
    x0, y0 = X.reshape(-1), Y.reshape(-1)
    A = len(offsets)
    di = torch.tensor([o[0] for o in offsets], dtype=torch.long)
    dj = torch.tensor([o[1] for o in offsets], dtype=torch.long)
    row = torch.arange(C) // W
    col = torch.arange(C) % W
    r2, c2 = row[:, None] + di[None], col[:, None] + dj[None]
    inside = (r2 >= 0) & (r2 < H) & (c2 >= 0) & (c2 < W)
    target = torch.where(inside, r2 * W + c2, torch.arange(C)[:, None])

    dx = (dj * cell).to(torch.float64)[None].expand(C, A)
    dy = (di * cell).to(torch.float64)[None].expand(C, A)
    T = k * dt
    vx, vy = dx / T, dy / T
    t = (torch.arange(samples, dtype=torch.float64) + 0.5) / samples
    ym = y0[:, None, None] + dy[..., None] * t  # [C, A, K] midpoints
    g1, g2 = (v.to(torch.float64) for v in terrain.gradient(ym))
    vy3 = vy[..., None]
    fx = (drag * vx - wx)[..., None].expand_as(ym)
    fy = drag * (1 + g1 * g1) * vy3 + m * g1 * (g2 * vy3 * vy3 + _GRAVITY) - wy
    ax, ay = fx / fmax, fy / fmax
    feasible = ((ax.abs() <= 1 + 1e-9) & (ay.abs() <= 1 + 1e-9)).all(-1) & inside
    gust = 2.0 * terrain.gust_std**2 / fmax**2
    ctrl_move = ctrl_w * k * ((ax * ax + ay * ay).mean(-1) + gust)
    # holding in place (an infeasible or off-grid move): F = (-W_x, m g h' - W_y)
    h1 = terrain.gradient(y0)[0].to(torch.float64)
    hold = ctrl_w * k * (((-wx) / fmax) ** 2 + ((m * _GRAVITY * h1 - wy) / fmax) ** 2 + gust)
    ctrl = torch.where(feasible, ctrl_move, hold[:, None].expand(C, A))
    target = torch.where(feasible, target, torch.arange(C)[:, None])

    # Finsler integral of the edge (zero for a move that stays)
    tt = torch.linspace(0.0, 1.0, samples + 1, dtype=torch.float64)
    zz = terrain.height(y0[:, None, None] + dy[..., None] * tt).to(torch.float64)
    seg = torch.sqrt(
        (dx[..., None] / samples) ** 2 + (dy[..., None] / samples) ** 2 + zz.diff(dim=-1) ** 2
    )
    length3 = seg.sum(-1)
    if isinstance(beta, SlopeBeta):
        b = beta.base + beta.gain * torch.atan(g1)
    else:
        b = torch.full_like(g1, float(beta))
    drift = (b * torch.sqrt(1 + g1 * g1)).mean(-1) * dy.clamp_min(0.0)
    F = w_e * math.sqrt(m) * length3 + w_d * drift
    F = torch.where(feasible, F, torch.zeros_like(F))
    plan_len = torch.where(feasible, torch.sqrt(dx * dx + dy * dy), torch.zeros_like(dx))

    # slip
    cx, cy = terrain.slip_center
    frac = _segment_disc_fraction(x0[:, None], y0[:, None], dx, dy, cx, cy, terrain.slip_radius)
    p_slip = 1.0 - (1.0 - terrain.slip_prob) ** (frac * k)
    p_slip = torch.where(feasible, p_slip, 0.0)
    # a robot holding inside the disc keeps rolling the dice
    stay_in = torch.hypot(x0 - cx, y0 - cy) < terrain.slip_radius
    p_hold = 1.0 - (1.0 - terrain.slip_prob) ** k
    p_slip = torch.where(~feasible & stay_in[:, None], p_hold, p_slip)

    xy = torch.stack((x0, y0), -1)
    dist, goal, start_cell = lattice_goal_and_start(
        xy, terrain.goal, terrain.goal_radius, terrain.start
    )
    progress = terrain.progress_weight * (dist[:, None] - dist[target])
    r = progress - ctrl
    if reward == "shaped":
        r = r - cost_coef / dt * F

    info = {
        "shape": (H, W),
        "offsets": offsets,
        "gamma": gamma_env**k,
        "gamma_env": gamma_env,
        "steps_per_move": k,
        "horizon": int(math.floor(terrain.horizon / k + 1e-9)),
        "finsler": F,
        "length": plan_len,
        "slip": p_slip,
        "feasible": feasible,
        "ctrl": ctrl,
        "reward_kind": reward,
        "cost_coef": cost_coef,
        "slip_center": terrain.slip_center,
        "slip_radius": terrain.slip_radius,
        "goal": terrain.goal,
        "goal_radius": terrain.goal_radius,
        "steep_y": terrain.steep_y,
        "layout": {"slope_deg": slope_deg, "wind": wind, **layout},
    }
    return lattice_fall_mdp(
        xy,
        target,
        p_slip,
        r,
        goal,
        start_cell,
        terrain.goal,
        goal_bonus=terrain.goal_bonus,
        fall_penalty=fall_penalty,
        info=info,
    )
