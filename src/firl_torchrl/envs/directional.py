r"""``DirectionalTerrain``: the fast, torch-batched 2-D point robot of the FiRL problem picture.

This class with its default layout is the task ``DirectionalTerrain-contour`` (the
mean-vs-CVaR test). The task id ``DirectionalTerrain`` is the seeds' terrain,
:class:`~firl_torchrl.envs.seeds_terrain.SeedsTerrain`, a subclass of this one.

A point robot with inertia crosses a slope to a goal. The terrain is a height field
``z = h(y)`` over the horizontal plane (``x`` runs across the slope along a contour line,
``y`` uphill):

.. math::

    h(y) = g_0\, y + (g_1 - g_0)\, w\, \mathrm{softplus}\big((y - y_s)/w\big),
    \qquad h'(y) = g_0 + (g_1 - g_0)\, \sigma\big((y - y_s)/w\big),

with ``g0 = tan(slope_deg)`` (12 deg by default) and ``g1 = tan(steep_deg)``: above
``y_s = steep_y`` the ground steepens to ``steep_deg`` (the uphill high-cost region: more
gravity to fight, and a larger drift cost with a slope-dependent ``beta``). The start is at
``(0, 0)``, the goal at ``(8, 0)`` on the same contour line, and the straight line between
them crosses a **slip zone**, a disc of radius ``slip_radius`` about ``(4, 0)``: at every step
spent inside it the robot slips with probability ``slip_prob`` and the episode terminates as a
fall (the rare failure). A lateral wind (a constant force plus Ornstein-Uhlenbeck gusts) blows.
Going around the disc (downhill, then climbing back to the goal's contour; the uphill side
is steep) costs a little more distance, climbing energy and Finsler drift, but is safe: a
risk-neutral policy goes straight through, a CVaR policy on the Finsler cost curves around.

**Dynamics** (exact Lagrangian of a bead of mass ``m`` on the surface, generalised
coordinates ``q = (x, y)``, semi-implicit Euler with step ``dt``):

.. math::

    M(q) = m \begin{pmatrix} 1 & 0 \\ 0 & 1 + h'^2 \end{pmatrix}, \qquad
    M \ddot q = Q - \begin{pmatrix} 0 \\ m h' h'' \dot y^2 + m g h' \end{pmatrix},
    \qquad Q = f_{max}\, a + W - \tfrac{c}{m} M \dot q,

``a`` the action in ``[-1, 1]^2`` (actuator saturation: values outside are saturated, the way
a motor's torque limit is), ``W`` the horizontal wind force and ``c`` a viscous drag on the
world velocity. The body heading ``psi`` follows the direction of travel with time constant
``1/turn_rate`` (a point robot with yaw inertia), so gusts and sharp turns show up as
lateral slip in the Finsler friction term.

**Keys written** (float32; the same ``("physics", ...)`` keys as
:class:`~firl_torchrl.transforms.MujocoKinematics`, so
:class:`~firl_torchrl.transforms.FinslerTransform` works unchanged):

* ``"observation"`` ``[N, 8]``: ``x, y, vx, vy, goal_x - x, goal_y - y, cos psi, sin psi``;
* ``keys.TASK_SUCCESS`` / ``keys.TASK_FALL`` (``("task", "success")`` / ``("task", "fall")``)
  ``[N, 1]`` bool, observation entries (the same keys as every registered task):
  the goal was reached / the robot slipped at this step (``False`` at reset). Both imply
  ``terminated``;
* ``keys.QVEL`` ``[N, 2]`` = ``(vx, vy)``; ``keys.MASS_MATRIX`` ``[N, 2, 2]`` = ``M(q)``;
* ``keys.BODY_LINVEL`` ``[N, 3]`` = ``(vx, vy, h' vy)``; ``keys.ROOT_POS`` = ``(x, y, h)``;
* ``keys.NORMAL`` = ``(0, -h', 1)/sqrt(1 + h'^2)``; ``keys.UP`` = gravity's opposite
  projected into the tangent plane, unit (zeros on flat ground); ``keys.HEADING`` = the
  tangent vector whose plan view points along ``psi``, projected into the (reported) tangent
  plane. With ``normal_noise_deg > 0`` the reported normal is tilted about a random tangent
  axis by an angle ``~ N(0, sigma)`` each step, and up/heading follow it (perception noise,
  as in MujocoKinematics); the physics never sees the noise;
* ``keys.POWER`` ``[N, 1]`` = ``|f_max a_x vx| + |f_max a_y vy|`` (W), the
  ``sum_j |tau_j qvel_j|`` of the MuJoCo tasks, at the end of the step;
* ``keys.CONTACT_FORCE`` ``[N, 1]``: the normal force of the ground on the bead,
  ``m (g + h'' vy^2) / sqrt(1 + h'^2)``, plus an impact spike ``m |v| / impact_time`` at the
  step the robot slips (the fall stops its momentum within ``impact_time``).

Through :func:`~firl_torchrl.envs.make_env` (``"DirectionalTerrain-contour"``) the registry
adds, as for every task, ``"step_count"`` and ``("task", "distance")``: the progress along the
plan-view direction from ``start`` to ``goal`` since the reset (:func:`build_one`).

**Reward** (the task's own; the Finsler cost is added by FinslerTransform):
``progress_weight * (d_{t-1} - d_t) - ctrl_cost_weight * ||a||^2 + goal_bonus * success``,
``d`` the horizontal distance to the goal.

**Done**: goal reached (``d < goal_radius``) -> ``terminated`` and ``success``; slip ->
``terminated`` and ``fall`` (a slip wins if both happen); ``horizon`` steps ->
``truncated``. Finished envs are reset the TorchRL way, per env, through the ``"_reset"``
mask (``env.rollout(..., break_when_any_done=False)``, ``step_and_maybe_reset``, collectors).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from firl_torchrl import keys
from firl_torchrl.envs.task import TaskFinish, check_num_envs
from firl_torchrl.geometry.terrain import DirectionalLayout, xy_pair

__all__ = [
    "DirectionalTerrain",
    "DIRECTIONAL_LAYOUTS",
    "DIRECTIONAL_OVERRIDES",
    "build_one",
    "xy_pair",
]

_GRAVITY = 9.81
#: initial heading "velocity" (m/s) pointing at the goal: the robot starts facing it
_HEADING_SEED = 1e-3
#: (key, shape, first row) of the physics keys in the output buffer of ``_outputs``
_PHYSICS_LAYOUT = (
    (keys.QVEL, (2,), 9),
    (keys.MASS_MATRIX, (2, 2), 11),
    (keys.BODY_LINVEL, (3,), 15),
    (keys.UP, (3,), 18),
    (keys.NORMAL, (3,), 21),
    (keys.HEADING, (3,), 24),
    (keys.POWER, (1,), 27),
    (keys.CONTACT_FORCE, (1,), 28),
    (keys.ROOT_POS, (3,), 29),
)
# the sub-keys under keys.PHYSICS (the physics dict of _outputs is nested by hand: fast)
_UP, _NORMAL, _HEADING = keys.UP[-1], keys.NORMAL[-1], keys.HEADING[-1]
# likewise the task flags under keys.TASK
_SUCCESS, _FALL = keys.TASK_SUCCESS[-1], keys.TASK_FALL[-1]


def _unit(v: torch.Tensor) -> torch.Tensor:
    n = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    return v / n.clamp_min(1e-12)


class DirectionalTerrain(EnvBase):
    r"""Batched point robot on a 12 deg slope with a slip zone, a steep uphill band and wind.

    See the module docstring for the terrain, the dynamics and every key. All state lives in
    ``[N]``-shaped tensors on ``device`` and every step is a handful of vectorised torch ops
    (no Python loop over envs).

    Args:
        num_envs: number of robots ``N`` (the env's batch size is ``[N]``); ``None``: one
            unbatched robot (batch size ``[]``, what ``make_env`` gives without ``num_envs``).
        slope_deg: slope of the base terrain, degrees in ``[0, 60)``.
        wind: constant horizontal wind force (N). A number is the lateral (``y``, uphill
            positive) component; a pair is ``(W_x, W_y)``.
        normal_noise_deg: std (degrees) of the perception noise on the reported normal.
        seed: seed of the env's generator (slips, gusts, starts, noise); ``None`` draws one
            from torch's global generator, so ``torch.manual_seed`` makes it reproducible.
        device: where the state and the outputs live.

    Keyword Args:
        steep_deg: slope of the uphill high-cost region (``>= slope_deg``).
        steep_y: where (``y``, m) the ground steepens; ``steep_width``: width of the bend.
        slip_center, slip_radius, slip_prob: the slip disc and the per-step slip probability
            inside it.
        start, goal: start and goal (plan coordinates, m); ``start_noise``: half-width of the
            uniform start randomisation per axis; ``goal_radius``: success radius.
        gust_std, gust_tau: stationary std (N, per axis) and correlation time (s) of the OU
            gusts added to ``wind``.
        mass, max_force, drag, turn_rate, impact_time: physical constants (kg, N, N s/m,
            1/s, s).
        dt: control step (s); ``horizon``: steps before truncation.
        progress_weight, ctrl_cost_weight, goal_bonus: reward terms.

    Examples:
        >>> import torch
        >>> from torchrl.envs.utils import check_env_specs
        >>> from firl_torchrl.envs.directional import DirectionalTerrain
        >>> env = DirectionalTerrain(num_envs=8, seed=0)
        >>> check_env_specs(env)
        >>> td = env.rollout(50, break_when_any_done=False)
        >>> td["next", "physics", "power"].shape
        torch.Size([8, 50, 1])
        >>> env.dt
        0.05
    """

    def __init__(
        self,
        num_envs: int | None = 1,
        slope_deg: float = 12.0,
        wind: float | Sequence[float] = 0.5,
        normal_noise_deg: float = 0.0,
        seed: int | None = None,
        device: torch.device | str = "cpu",
        *,
        steep_deg: float = 26.0,
        steep_y: float = 1.2,
        steep_width: float = 0.15,
        slip_center: Sequence[float] = (4.0, 0.0),
        slip_radius: float = 1.0,
        slip_prob: float = 0.01,
        start: Sequence[float] = (0.0, 0.0),
        goal: Sequence[float] = (8.0, 0.0),
        start_noise: float = 0.25,
        goal_radius: float = 0.4,
        gust_std: float = 0.5,
        gust_tau: float = 1.0,
        mass: float = 1.0,
        max_force: float = 6.0,
        drag: float = 2.0,
        turn_rate: float = 4.0,
        impact_time: float = 0.02,
        dt: float = 0.05,
        horizon: int = 200,
        progress_weight: float = 1.0,
        ctrl_cost_weight: float = 0.01,
        goal_bonus: float = 1.0,
    ) -> None:
        batch = torch.Size([]) if check_num_envs(num_envs) is None else torch.Size([num_envs])
        num_envs = 1 if num_envs is None else int(num_envs)
        # the layout checks and normalises every layout / physics / reward argument (the
        # arguments of the same names; the lattice model reads the same object)
        args = locals()
        layout = DirectionalLayout(
            **{f.name: args[f.name] for f in dataclasses.fields(DirectionalLayout)}
        )
        super().__init__(device=device, batch_size=batch)
        self.num_envs = num_envs
        self._layout = layout
        for field in dataclasses.fields(layout):
            setattr(self, field.name, getattr(layout, field.name))
        self._g0, self._g1 = layout.grades
        self._gust_decay = math.exp(-self.dt / self.gust_tau)
        self._gust_kick = self.gust_std * math.sqrt(1.0 - self._gust_decay**2)
        self._heading_gain = 1.0 - math.exp(-self.turn_rate * self.dt)

        n, dev = num_envs, self.device
        # structure-of-arrays state, one contiguous row per quantity (fast on CPU):
        # x, y, vx, vy, sx, sy (low-passed velocity: the heading), gust_x, gust_y, dist
        self._state = torch.zeros(9, n, device=dev)
        self._steps = torch.zeros(n, dtype=torch.int64, device=dev)
        face = (self.goal[0] - self.start[0], self.goal[1] - self.start[1])
        norm = math.hypot(*face)
        self._face = (face[0] / norm, face[1] / norm) if norm > 0 else (1.0, 0.0)
        self._zeros = torch.zeros(n, device=dev)
        self._mass_row = torch.full((n,), self.mass, device=dev)
        self._generator = torch.Generator(device=dev)
        # perception noise has its own stream, so it never changes the physics' draws
        self._noise_generator = torch.Generator(device=dev)
        self._make_specs()
        if seed is None:
            seed = int(torch.randint(0, 2**62, (), dtype=torch.int64).item())
        self.set_seed(seed)

    # -- specs -----------------------------------------------------------------------------
    def _make_specs(self) -> None:
        bs, dev = self.batch_size, self.device

        def box(*shape: int) -> Unbounded:
            return Unbounded(shape=(*bs, *shape), dtype=torch.float32, device=dev)

        def flag() -> Categorical:
            return Categorical(n=2, shape=(*bs, 1), dtype=torch.bool, device=dev)

        physics = Composite(
            {key[-1]: box(*shape) for key, shape, _ in _PHYSICS_LAYOUT}, shape=bs, device=dev
        )
        self.observation_spec = Composite(
            {
                "observation": box(8),
                keys.TASK_SUCCESS: flag(),
                keys.TASK_FALL: flag(),
                keys.PHYSICS: physics,
            },
            shape=bs,
            device=dev,
        )
        self.action_spec = Bounded(-1.0, 1.0, shape=(*bs, 2), dtype=torch.float32, device=dev)
        self.reward_spec = box(1)
        self.done_spec = Composite(
            {"done": flag(), "terminated": flag(), "truncated": flag()}, shape=bs, device=dev
        )

    # -- terrain ------------------------------------------------------------------------
    def height(self, y: torch.Tensor) -> torch.Tensor:
        """Terrain height ``h(y)`` (m), any shape (:meth:`DirectionalLayout.height`)."""
        return self._layout.height(y)

    def gradient(self, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(h'(y), h''(y))``, any shape (:meth:`DirectionalLayout.gradient`)."""
        return self._layout.gradient(y)

    def slope_angle(self, y: torch.Tensor) -> torch.Tensor:
        """Local slope angle ``atan(h'(y))`` (radians), any shape."""
        return torch.atan(self.gradient(y)[0])

    # -- TorchRL API --------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.randint(0, 2**62, (), dtype=torch.int64).item())
        self._generator.manual_seed(int(seed))
        self._noise_generator.manual_seed(int(seed) + 1)

    # the simulation is not differentiable: a policy called in grad mode (env.rollout with an
    # actor) must not make the state views autograd-tracked
    @torch.no_grad()
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        st = self._reset_state(tensordict)
        dh, ddh = self.gradient(st[1])
        inv_s = torch.rsqrt(1.0 + dh * dh)
        contact = (_GRAVITY + ddh * st[3] * st[3]) * inv_s * self.mass
        flags = torch.zeros(5, self.num_envs, dtype=torch.bool, device=self.device)
        return self._outputs(dh, inv_s, None, self._zeros, contact, flags)

    def _reset_state(self, tensordict: TensorDictBase | None) -> torch.Tensor:
        """Draw fresh starts and gusts for the envs the ``"_reset"`` mask names (all without
        one); returns the state ``[9, N]``."""
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        n, dev, gen, st = self.num_envs, self.device, self._generator, self._state
        fresh = torch.empty_like(st)
        fresh[0:2] = torch.rand(2, n, generator=gen, device=dev)
        fresh[0].mul_(2.0 * self.start_noise).add_(self.start[0] - self.start_noise)
        fresh[1].mul_(2.0 * self.start_noise).add_(self.start[1] - self.start_noise)
        fresh[2:4] = 0.0
        fresh[4] = _HEADING_SEED * self._face[0]
        fresh[5] = _HEADING_SEED * self._face[1]
        fresh[6:8] = torch.randn(2, n, generator=gen, device=dev).mul_(self.gust_std)
        fresh[8] = torch.hypot(fresh[0] - self.goal[0], fresh[1] - self.goal[1])
        if mask is None:
            st.copy_(fresh)
            self._steps.zero_()
        else:
            m = mask.reshape(n)
            st.copy_(torch.where(m, fresh, st))
            self._steps.masked_fill_(m, 0)
        return st

    def _advance(self, fx: torch.Tensor, fy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The step after the velocity update, shared by the terrains: position (explicit
        Euler on the new velocity), mechanical power ``|f_x v_x| + |f_y v_y|``, the heading
        (the velocity low-passed with time constant ``1 / turn_rate``), the OU gusts (exact
        discretisation), the step count, and the progress toward the goal (plan distance
        before minus after). Returns ``(power, progress)``, each ``[N]``."""
        st, n = self._state, self.num_envs
        x, y, vx, vy, sx, sy, dist = st[0], st[1], st[2], st[3], st[4], st[5], st[8]
        x.add_(vx, alpha=self.dt)
        y.add_(vy, alpha=self.dt)
        power = (fx * vx).abs_() + (fy * vy).abs_()
        sx.add_(vx - sx, alpha=self._heading_gain)
        sy.add_(vy - sy, alpha=self._heading_gain)
        st[6:8].mul_(self._gust_decay).add_(
            torch.randn(2, n, generator=self._generator, device=self.device),
            alpha=self._gust_kick,
        )
        self._steps.add_(1)
        new_dist = torch.hypot(x - self.goal[0], y - self.goal[1])
        progress = dist - new_dist
        dist.copy_(new_dist)
        return power, progress

    @torch.no_grad()
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        n, dev, gen, st = self.num_envs, self.device, self._generator, self._state
        m, dt = self.mass, self.dt
        act = tensordict.get("action").to(torch.float32).clamp(-1.0, 1.0)
        act = act.reshape(n, 2).T.contiguous()
        x, y, vx, vy, sx, sy, gx, gy, dist = st.unbind(0)

        # generalised forces on q = (x, y) and the Lagrangian acceleration
        dh, ddh = self.gradient(y)
        metric = dh * dh + 1.0
        fx = act[0] * self.max_force
        fy = act[1] * self.max_force
        ax = (fx + gx + self.wind[0] - self.drag * vx) / m
        ay = (
            fy + gy + self.wind[1] - self.drag * metric * vy - m * dh * (ddh * vy * vy + _GRAVITY)
        ) / (m * metric)
        vx.add_(ax, alpha=dt)
        vy.add_(ay, alpha=dt)
        power, progress = self._advance(fx, fy)

        # events
        in_zone = torch.hypot(x - self.slip_center[0], y - self.slip_center[1]) < self.slip_radius
        fall = in_zone & (torch.rand(n, generator=gen, device=dev) < self.slip_prob)
        success = (dist < self.goal_radius) & ~fall
        terminated = fall | success
        truncated = (self._steps >= self.horizon) & ~terminated
        flags = torch.stack((success, fall, terminated | truncated, terminated, truncated), 0)

        dh, ddh = self.gradient(y)
        inv_s = torch.rsqrt(1.0 + dh * dh)
        contact = (_GRAVITY + ddh * vy * vy) * inv_s * m
        if self.slip_prob > 0:
            contact = contact + fall * (torch.hypot(vx, vy) * (m / self.impact_time))
        reward = (
            progress * self.progress_weight
            - (act * act).sum(0) * self.ctrl_cost_weight
            + success * self.goal_bonus
        )
        return self._outputs(dh, inv_s, reward, power, contact, flags)

    # -- outputs ------------------------------------------------------------------------
    def _outputs(
        self,
        dh: torch.Tensor,
        inv_s: torch.Tensor,
        reward: torch.Tensor | None,
        power: torch.Tensor,
        contact: torch.Tensor,
        flags: torch.Tensor,
    ) -> TensorDictBase:
        """One TensorDict with the observation, reward, flags and physics keys.

        Every float output is a row of one ``[32, N]`` buffer built by a single
        ``torch.stack`` (the keys are ``[N, k]`` views of its transpose), the flags rows of
        one ``[5, N]`` bool buffer.
        """
        x, y, vx, vy, sx, sy, _, _, _ = self._state.unbind(0)
        z = self._zeros
        # heading: plan direction of the low-passed velocity, lifted onto the surface
        inv_h = 1.0 / torch.hypot(sx, sy).clamp_min(1e-30)
        hx, hy = sx * inv_h, sy * inv_h
        inv_l = torch.rsqrt(1.0 + dh * dh * hy * hy)
        up_y, up_z = inv_s, dh * inv_s
        if self._g0 < 1e-6:  # up is zero on flat ground (the MujocoKinematics convention)
            sloped = dh > 1e-6
            up_y, up_z = up_y * sloped, up_z * sloped
        rows = torch.stack(
            (
                # observation (8)
                x,
                y,
                vx,
                vy,
                self.goal[0] - x,
                self.goal[1] - y,
                hx,
                hy,
                self._zeros if reward is None else reward,
                # physics: qvel (2), mass_matrix (4), body_linvel (3), up, normal, heading
                vx,
                vy,
                self._mass_row,
                z,
                z,
                (dh * dh + 1.0) * self.mass,
                vx,
                vy,
                dh * vy,
                z,
                up_y,
                up_z,
                z,
                -dh * inv_s,
                inv_s,
                hx * inv_l,
                hy * inv_l,
                dh * hy * inv_l,
                power,
                contact,
                x,
                y,
                self.height(y),
            ),
            0,
        ).T
        return self._pack(rows, reward is not None, flags)

    def _pack(self, rows: torch.Tensor, has_reward: bool, flags: torch.Tensor) -> TensorDictBase:
        """The output TensorDict of the ``[N, 32]`` rows (``_PHYSICS_LAYOUT``) and the
        ``[5, N]`` flags (success, fall, done, terminated, truncated)."""
        n = self.num_envs
        physics = {
            key[-1]: rows[:, start : start + math.prod(shape)].reshape(n, *shape)
            for key, shape, start in _PHYSICS_LAYOUT
        }
        if self.normal_noise_deg > 0:
            normal = self._noisy(physics[_NORMAL])
            up = -normal[:, 2:3] * normal
            up[:, 2] += 1.0
            up_norm = torch.linalg.vector_norm(up, dim=-1, keepdim=True)
            physics[_UP] = torch.where(up_norm > 1e-6, up / up_norm.clamp_min(1e-12), 0.0)
            heading = physics[_HEADING]
            heading = heading - (heading * normal).sum(-1, keepdim=True) * normal
            physics[_HEADING] = _unit(heading)
            physics[_NORMAL] = normal
        flags = flags.T
        out = {
            "observation": rows[:, 0:8],
            keys.PHYSICS: physics,
            keys.TASK: {_SUCCESS: flags[:, 0:1], _FALL: flags[:, 1:2]},
            "done": flags[:, 2:3],
            "terminated": flags[:, 3:4],
            "truncated": flags[:, 4:5],
        }
        if has_reward:  # a step (no reward at reset)
            out["reward"] = rows[:, 8:9]
        td = TensorDict(out, batch_size=[n], device=self.device)
        return td if self.batch_size else td.squeeze(0)

    def _noisy(self, normal: torch.Tensor) -> torch.Tensor:
        """Tilt ``normal`` by an angle ``~ N(0, sigma)`` about a random tangent axis."""
        n, dev, gen = self.num_envs, self.device, self._noise_generator
        axis = _unit(torch.linalg.cross(normal, torch.randn(n, 3, generator=gen, device=dev)))
        angle = math.radians(self.normal_noise_deg) * torch.randn(n, 1, generator=gen, device=dev)
        # Rodrigues' rotation about an axis orthogonal to the normal
        return normal * torch.cos(angle) + torch.linalg.cross(axis, normal) * torch.sin(angle)

    # -- state access (tests, scripted evaluation) -------------------------------------
    @property
    def position(self) -> torch.Tensor:
        """Plan position ``[N, 2]`` (a copy)."""
        return self._state[0:2].T.clone()

    @property
    def velocity(self) -> torch.Tensor:
        """Generalised velocity ``[N, 2]`` (a copy)."""
        return self._state[2:4].T.clone()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_envs={self.num_envs}, slope_deg={self.slope_deg}, "
            f"steep_deg={self.steep_deg}, wind={self.wind}, slip_prob={self.slip_prob}, "
            f"normal_noise_deg={self.normal_noise_deg}, device={self.device})"
        )


#: DirectionalTerrain's keyword-only layout / physics / reward arguments, also overrides
#: (``task.env_kwargs`` in the recipes; tests keep this list equal to the signature's)
DIRECTIONAL_OVERRIDES = (
    "steep_deg",
    "steep_y",
    "steep_width",
    "slip_center",
    "slip_radius",
    "slip_prob",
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

#: layout arguments of each task id built on this class (overrides still win); the task id
#: ``DirectionalTerrain`` is the seeds' terrain (:mod:`firl_torchrl.envs.seeds_terrain`)
DIRECTIONAL_LAYOUTS: dict[str, dict] = {
    # goal (8, 0) on the start's contour line, slip disc (4, 0) r=1 on the straight line
    "DirectionalTerrain-contour": {
        "slip_center": (4.0, 0.0),
        "slip_radius": 1.0,
        "goal": (8.0, 0.0),
    },
}


def build_one(
    *, layout: str | None = None, num_envs: int | None = None, **kwargs
) -> tuple[DirectionalTerrain, TaskFinish]:
    r"""The registry's ``build_one`` of ``DirectionalTerrain-contour`` (this class's layouts).

    ``layout`` is the id's suffix (``"contour"``: :data:`DIRECTIONAL_LAYOUTS`; ``None``: the
    class defaults, which are the same layout); ``kwargs`` are the env's arguments (overrides
    win over the layout's). The env steps
    ``num_envs`` robots itself, writes its own physics keys, success and fall, and truncates
    at ``horizon``; the registry adds ``"step_count"`` and ``("task", "distance")``: the
    plan-view progress along the straight start-to-goal direction,
    ``(root_pos - root_pos_at_reset) . (goal - start) / |goal - start|`` (the direction's
    ``z`` is 0, so climbing does not count as progress).

    Examples:
        >>> from firl_torchrl.envs.directional import build_one
        >>> env, finish = build_one(layout="contour", num_envs=2, goal=(0.0, 5.0))
        >>> env.goal, finish.forward
        ((0.0, 5.0), (0.0, 1.0, 0.0))
    """
    base = {} if layout is None else DIRECTIONAL_LAYOUTS[f"DirectionalTerrain-{layout}"]
    env = DirectionalTerrain(num_envs=num_envs, **{**base, **kwargs})
    return env, TaskFinish(forward=(*env._face, 0.0))
