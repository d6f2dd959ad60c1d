r"""``DirectionalTerrain``: the continuous point robot on the seeds' terrain.

:class:`SeedsTerrain` is :class:`~firl_torchrl.envs.directional.DirectionalTerrain` (same
state layout, specs, seeding, wind and gusts, heading lag, perception noise, output packing)
on the terrain of the lattice model :mod:`firl_torchrl.exact.terrain_lattice`, so the exact
optima of docs/terrain_exact.md are its yardstick. Nothing is declared twice:

* **Terrain**: a :class:`~firl_torchrl.exact.terrain_lattice.TerrainLayout` (default: the
  chosen layout) gives ``h(x, y)`` (base grade uphill along ``+y`` and a Gaussian knoll on
  the direct line), its gradient and Hessian; start ``(0, 0)`` below, goal ``(0, 10)``
  uphill, goal radius 1.0 m, the progress weight and the goal bonus (30) come from it.
* **Slip hazard**: :mod:`firl_torchrl.geometry.hazard` with the layout's ``mu_along``,
  ``mu_lateral``, ``lam_max`` (falls per metre) and ``slip_width``. After each step, at the
  new position with the body heading ``e`` (the low-passed direction of travel) and the
  lateral speed ``v_perp = v . e_perp`` (plan view),

  .. math::

      u = \mathrm{friction\_utilisation}(\nabla h \cdot e,\ \nabla h \cdot e_\perp,
          \mu_\parallel, \mu_\perp, v_\perp, v_s), \qquad
      p_{step} = 1 - \exp(-\lambda(u)\, |v_{plan}|\, dt),

  and the robot slips (a terminal fall) with probability ``p_step``. The lattice is the
  ``v_perp = 0`` case: a robot walking a lattice edge along its heading meets the edge's
  slip probability as ``dt -> 0``. At rest ``p = 0`` (no exposure); on flat ground with
  no side slip ``u = 0``. ``u >= 1`` (for ``v_perp = 0``) is the lattice's slip region.
* **Dynamics**: the exact Lagrangian of a bead of mass ``m`` on ``z = h(x, y)``, ``q = (x,
  y)``: ``M(q) = m (I + g g^T)`` with ``g = grad h``, and

  .. math::

      M \ddot q = Q - m\,(\dot q^T H \dot q + G)\, g, \qquad
      Q = f_{max}\, a + W - c\,(I + g g^T)\, \dot q,

  (``H`` the Hessian of ``h``, ``G = 9.81``), solved with Sherman-Morrison,
  ``M^{-1} = (I - g g^T / (1 + |g|^2)) / m``; semi-implicit Euler. With ``g = (0, h'(y))``
  this is DirectionalTerrain's 1-D dynamics.
* **Wind**: the constant force ``wind`` (default ``(0.5, 0)`` N: across the direct line,
  lateral to the climb) plus the parent's Ornstein-Uhlenbeck gusts.
* **Rewards** (the lattice's task reward): ``progress_weight * (d_{t-1} - d_t)`` with ``d``
  the plan distance to the goal, ``goal_bonus`` on entering the goal disc, nothing after a
  fall (it forfeits the rest); ``ctrl_cost_weight`` 0. The Finsler shaping and the fall
  cost are the recipes' (``FinslerTransform``, ``FallCost``).
* **Keys**: the parent's (module docstring of :mod:`~firl_torchrl.envs.directional`), with
  the 2-D surface: ``keys.NORMAL = (-g_x, -g_y, 1) / s`` (``s = sqrt(1 + |g|^2)``),
  ``keys.UP = (g_x, g_y, |g|^2) / (|g| s)`` (the steepest-ascent tangent, zeros where
  ``|g| = 0``), ``keys.HEADING`` the plan heading lifted onto the surface,
  ``keys.BODY_LINVEL = (v_x, v_y, g . v)``, ``keys.MASS_MATRIX = M(q)``,
  ``keys.ROOT_POS = (x, y, h)``, ``keys.CONTACT_FORCE = m (G + v^T H v) / s`` plus the impact
  spike of a fall. The uphill direction and grade vary with position (the knoll).

Units: metres, seconds, kg, N. The default ``max_force`` (20 N for 1 kg) climbs the knoll's
steepest flank (grade about 1.0) at 1 m/s, the lattice's speed; ``horizon`` 600 steps of
0.05 s (30 s: the tack of docs/terrain_exact.md is 17.3 m). The plane is unbounded (the
lattice's ``x_range`` / ``y_range`` are its grid only).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase

from firl_torchrl.envs.directional import _GRAVITY, DirectionalTerrain
from firl_torchrl.envs.task import TaskFinish
from firl_torchrl.exact.terrain_lattice import TerrainLayout
from firl_torchrl.geometry.hazard import (
    friction_utilisation,
    gravity_traction,
    slip_probability,
    slip_rate,
)

__all__ = ["SeedsTerrain", "SEEDS_OVERRIDES", "build_one"]


def _layout(terrain: TerrainLayout | Mapping[str, Any] | None) -> TerrainLayout:
    if terrain is None:
        return TerrainLayout()
    if isinstance(terrain, TerrainLayout):
        return terrain
    if isinstance(terrain, Mapping):
        return TerrainLayout().replace(**dict(terrain))
    raise TypeError(
        f"terrain must be a TerrainLayout or a mapping of its fields (e.g. "
        f"{{'mu_lateral': 0.45}}), got {type(terrain).__name__}."
    )


class SeedsTerrain(DirectionalTerrain):
    r"""Batched point robot climbing the seeds' terrain (module docstring: every choice).

    Args:
        num_envs, normal_noise_deg, seed, device: as in ``DirectionalTerrain``.
        slope_deg: ``None`` keeps the layout's base grade (0.40, 21.8 deg); a number sets
            ``grade = tan(slope_deg)`` (the slope sweep).
        wind: constant horizontal wind force (N); a number is the ``x`` (across the direct
            line) component, a pair ``(W_x, W_y)``.

    Keyword Args:
        terrain: the :class:`TerrainLayout` (or a mapping of fields replacing the default's).
        slip_speed: ``v_s`` (m/s), the lateral slip speed that alone uses the whole lateral
            friction budget.
        start, goal, goal_radius, progress_weight, goal_bonus: ``None`` takes the layout's.
        start_noise, gust_std, gust_tau, mass, max_force, drag, turn_rate, impact_time, dt,
            horizon, ctrl_cost_weight: as in ``DirectionalTerrain``.

    Examples:
        >>> import torch
        >>> from firl_torchrl.envs.seeds_terrain import SeedsTerrain
        >>> env = SeedsTerrain(num_envs=4, seed=0)
        >>> env.goal, env.goal_radius, env.terrain.grade
        ((0.0, 10.0), 1.0, 0.4)
        >>> td = env.rollout(20, break_when_any_done=False)
        >>> td["next", "physics", "up"].shape
        torch.Size([4, 20, 3])
    """

    def __init__(
        self,
        num_envs: int | None = 1,
        slope_deg: float | None = None,
        wind: float | Sequence[float] = (0.5, 0.0),
        normal_noise_deg: float = 0.0,
        seed: int | None = None,
        device: torch.device | str = "cpu",
        *,
        terrain: TerrainLayout | Mapping[str, Any] | None = None,
        slip_speed: float = 1.0,
        start: Sequence[float] | None = None,
        goal: Sequence[float] | None = None,
        start_noise: float = 0.25,
        goal_radius: float | None = None,
        gust_std: float = 0.5,
        gust_tau: float = 1.0,
        mass: float = 1.0,
        max_force: float = 20.0,
        drag: float = 2.0,
        turn_rate: float = 4.0,
        impact_time: float = 0.02,
        dt: float = 0.05,
        horizon: int = 600,
        progress_weight: float | None = None,
        ctrl_cost_weight: float = 0.0,
        goal_bonus: float | None = None,
    ) -> None:
        layout = _layout(terrain)
        if slope_deg is not None:
            if not (isinstance(slope_deg, (int, float)) and 0.0 <= slope_deg < 60.0):
                raise ValueError(
                    f"slope_deg must lie in [0, 60) degrees or be None, got {slope_deg!r}."
                )
            layout = layout.replace(grade=math.tan(math.radians(slope_deg)))
        if not (isinstance(slip_speed, (int, float)) and math.isfinite(slip_speed)):
            raise ValueError(f"slip_speed must be a finite number > 0, got {slip_speed!r}.")
        if slip_speed <= 0:
            raise ValueError(f"slip_speed must be a finite number > 0, got {slip_speed!r}.")
        if isinstance(wind, (int, float)):
            wind = (float(wind), 0.0)
        super().__init__(
            num_envs=num_envs,
            slope_deg=0.0,
            wind=wind,
            normal_noise_deg=normal_noise_deg,
            seed=seed,
            device=device,
            steep_deg=0.0,
            slip_prob=0.0,
            slip_radius=0.0,
            start=layout.start if start is None else start,
            goal=layout.goal if goal is None else goal,
            start_noise=start_noise,
            goal_radius=layout.goal_radius if goal_radius is None else goal_radius,
            gust_std=gust_std,
            gust_tau=gust_tau,
            mass=mass,
            max_force=max_force,
            drag=drag,
            turn_rate=turn_rate,
            impact_time=impact_time,
            dt=dt,
            horizon=horizon,
            progress_weight=layout.progress_weight if progress_weight is None else progress_weight,
            ctrl_cost_weight=ctrl_cost_weight,
            goal_bonus=layout.goal_bonus if goal_bonus is None else goal_bonus,
        )
        self.terrain = layout
        self.slope_deg = math.degrees(math.atan(layout.grade))
        self.steep_deg = self.slope_deg
        self.slip_speed = float(slip_speed)
        #: the friction-ellipse use ``u`` of the last step ``[N]`` (0 after a reset)
        self.last_utilisation = torch.zeros(self.num_envs, device=self.device)

    @property
    def forward_direction(self) -> tuple[float, float, float]:
        """The task's forward direction (world frame, unit): the plan-view start-to-goal
        direction ``(goal - start) / |goal - start|`` with ``z = 0``, so climbing is not
        progress. The registry's ``("task", "distance")`` and the evaluation's
        ``("episode", "distance")`` (:func:`firl_torchrl.evaluation.prepare_env`) both
        measure along it (uphill ``+y`` here, where ``EnergyMeter``'s default "world ``+x``
        along the slope" would be across the slope)."""
        return (*self._face, 0.0)

    # -- terrain (the layout's; nothing re-declared) ------------------------------------
    def height(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        """Terrain height ``h(x, y)`` (m): ``TerrainLayout.height``."""
        return self.terrain.height(x, y)

    def gradient(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        """``grad h`` ``[..., 2]``: ``TerrainLayout.gradient``."""
        return self.terrain.gradient(x, y)

    def slope_angle(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        """Local slope angle ``atan |grad h|`` (radians)."""
        return torch.atan(torch.linalg.vector_norm(self.gradient(x, y), dim=-1))

    def utilisation(
        self,
        x: torch.Tensor,
        y: torch.Tensor,
        heading: torch.Tensor,
        lateral_speed: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Friction-ellipse use ``u`` at ``(x, y)`` for a plan heading ``[..., 2]`` and a
        lateral slip speed (m/s; ``None``: 0, the lattice's case)."""
        P = self.terrain
        along, lateral = gravity_traction(self.gradient(x, y), heading)
        return friction_utilisation(
            along,
            lateral,
            P.mu_along,
            P.mu_lateral,
            lateral_speed=lateral_speed,
            slip_speed=self.slip_speed,
        )

    def slip_probability(self, u: torch.Tensor, distance: torch.Tensor | float) -> torch.Tensor:
        """Probability of a slip over ``distance`` metres of plan travel at use ``u``."""
        P = self.terrain
        return slip_probability(slip_rate(u, P.lam_max, P.slip_width), distance, dim=None)

    # -- TorchRL API --------------------------------------------------------------------
    @torch.no_grad()
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        st = self._reset_state(tensordict)
        x, y, vx, vy = st[0], st[1], st[2], st[3]
        grad = self.gradient(x, y)
        gx, gy = grad[:, 0], grad[:, 1]
        hxx, hxy, hyy = self.terrain.hessian(x, y)
        inv_s = torch.rsqrt(1.0 + gx * gx + gy * gy)
        curv = hxx * vx * vx + 2.0 * hxy * vx * vy + hyy * vy * vy
        contact = (_GRAVITY + curv) * inv_s * self.mass
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        if mask is None:
            self.last_utilisation.zero_()
        else:
            self.last_utilisation.masked_fill_(mask.reshape(self.num_envs), 0.0)
        flags = torch.zeros(5, self.num_envs, dtype=torch.bool, device=self.device)
        return self._outputs_2d(gx, gy, inv_s, None, self._zeros, contact, flags)

    @torch.no_grad()
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        n, dev, gen, st = self.num_envs, self.device, self._generator, self._state
        m, dt = self.mass, self.dt
        act = tensordict.get("action").to(torch.float32).clamp(-1.0, 1.0)
        act = act.reshape(n, 2).T.contiguous()
        x, y, vx, vy, sx, sy, wx, wy, dist = st.unbind(0)

        # Lagrangian of a bead on z = h(x, y): M = m (I + g g^T), Sherman-Morrison inverse
        grad = self.gradient(x, y)
        gx, gy = grad[:, 0], grad[:, 1]
        hxx, hxy, hyy = self.terrain.hessian(x, y)
        gv = gx * vx + gy * vy
        curv = hxx * vx * vx + 2.0 * hxy * vx * vy + hyy * vy * vy
        fx = act[0] * self.max_force
        fy = act[1] * self.max_force
        lift = m * (curv + _GRAVITY)
        rx = fx + wx + self.wind[0] - self.drag * (vx + gx * gv) - lift * gx
        ry = fy + wy + self.wind[1] - self.drag * (vy + gy * gv) - lift * gy
        gr = (gx * rx + gy * ry) / (1.0 + gx * gx + gy * gy)
        vx.add_((rx - gx * gr) / m, alpha=dt)
        vy.add_((ry - gy * gr) / m, alpha=dt)
        power, progress = self._advance(fx, fy)

        # events: progress, the physical slip hazard at the new state, goal
        ex, ey = self._plan_heading(sx, sy)
        heading = torch.stack((ex, ey), -1)
        v_perp = vy * ex - vx * ey
        u = self.utilisation(x, y, heading, lateral_speed=v_perp)
        self.last_utilisation.copy_(u)
        speed = torch.hypot(vx, vy)
        p = self.slip_probability(u, speed * dt)
        fall = torch.rand(n, generator=gen, device=dev) < p
        success = (dist < self.goal_radius) & ~fall
        terminated = fall | success
        truncated = (self._steps >= self.horizon) & ~terminated
        flags = torch.stack((success, fall, terminated | truncated, terminated, truncated), 0)

        grad = self.gradient(x, y)
        gx, gy = grad[:, 0], grad[:, 1]
        hxx, hxy, hyy = self.terrain.hessian(x, y)
        inv_s = torch.rsqrt(1.0 + gx * gx + gy * gy)
        curv = hxx * vx * vx + 2.0 * hxy * vx * vy + hyy * vy * vy
        contact = (_GRAVITY + curv) * inv_s * m + fall * (speed * (m / self.impact_time))
        reward = (
            progress * self.progress_weight
            - (act * act).sum(0) * self.ctrl_cost_weight
            + success * self.goal_bonus
        )
        return self._outputs_2d(gx, gy, inv_s, reward, power, contact, flags)

    def _plan_heading(
        self, sx: torch.Tensor, sy: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Unit plan heading of the low-passed velocity (the start's facing if it vanishes)."""
        norm = torch.hypot(sx, sy)
        ok = norm > 1e-20
        inv = 1.0 / norm.clamp_min(1e-20)
        return (
            torch.where(ok, sx * inv, self._face[0]),
            torch.where(ok, sy * inv, self._face[1]),
        )

    def _outputs_2d(
        self,
        gx: torch.Tensor,
        gy: torch.Tensor,
        inv_s: torch.Tensor,
        reward: torch.Tensor | None,
        power: torch.Tensor,
        contact: torch.Tensor,
        flags: torch.Tensor,
    ) -> TensorDictBase:
        """The parent's output rows (``_PHYSICS_LAYOUT``) on the 2-D surface."""
        x, y, vx, vy, sx, sy, _, _, _ = self._state.unbind(0)
        z = self._zeros
        hx, hy = self._plan_heading(sx, sy)
        gh = gx * hx + gy * hy
        inv_l = torch.rsqrt(1.0 + gh * gh)
        g2 = gx * gx + gy * gy
        gnorm = torch.sqrt(g2)
        sloped = gnorm > 1e-6
        inv_up = torch.where(sloped, inv_s / gnorm.clamp_min(1e-6), 0.0)
        m = self.mass
        rows = torch.stack(
            (
                x,
                y,
                vx,
                vy,
                self.goal[0] - x,
                self.goal[1] - y,
                hx,
                hy,
                z if reward is None else reward,
                # qvel (2), mass_matrix (4), body_linvel (3), up, normal, heading
                vx,
                vy,
                m * (1.0 + gx * gx),
                m * gx * gy,
                m * gx * gy,
                m * (1.0 + gy * gy),
                vx,
                vy,
                gx * vx + gy * vy,
                gx * inv_up,
                gy * inv_up,
                g2 * inv_up,
                -gx * inv_s,
                -gy * inv_s,
                inv_s,
                hx * inv_l,
                hy * inv_l,
                gh * inv_l,
                power,
                contact,
                x,
                y,
                self.height(x, y),
            ),
            0,
        ).T
        return self._pack(rows, reward is not None, flags)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_envs={self.num_envs}, grade={self.terrain.grade}, "
            f"wind={self.wind}, normal_noise_deg={self.normal_noise_deg}, device={self.device})"
        )


#: SeedsTerrain's keyword-only arguments, also overrides (``task.env_kwargs`` in the recipes)
SEEDS_OVERRIDES = (
    "terrain",
    "slip_speed",
    "start",
    "goal",
    "start_noise",
    "goal_radius",
    "gust_std",
    "gust_tau",
    "mass",
    "max_force",
    "drag",
    "turn_rate",
    "impact_time",
    "dt",
    "horizon",
    "progress_weight",
    "ctrl_cost_weight",
    "goal_bonus",
)


def build_one(*, num_envs: int | None = None, **kwargs) -> tuple[SeedsTerrain, TaskFinish]:
    """The registry's ``build_one`` of ``DirectionalTerrain``: progress along the
    plan-view direction from start to goal (:attr:`SeedsTerrain.forward_direction`)."""
    env = SeedsTerrain(num_envs=num_envs, **kwargs)
    return env, TaskFinish(forward=env.forward_direction)
