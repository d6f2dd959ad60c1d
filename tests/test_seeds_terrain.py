"""DirectionalTerrain (firl_torchrl.envs.seeds_terrain): the continuous env on the
seeds' terrain, checked against the lattice model's exact answers (docs/terrain_exact.md).

The ground-truth check drives a scripted path follower along the lattice's exact optimal
paths in many envs at once and compares the Monte-Carlo fall probability with the lattice's
exact ``path_report`` P(fall). Two estimates of the continuous P(fall): the fall count
(binomial, Wilson interval at z = 3) and the *conditional* estimate ``1 - mean exp(-sum
-log(1 - p_step))`` over the envs' trajectories (the hazard each trajectory met, a
Rao-Blackwellised estimate with far less variance; it averages over the wind only).

Why the continuous value may differ from the lattice's, and the tolerances:

* (a) straight up x = 0 (no turning): the robot walks the lattice's edges with a small
  wind-driven side slip; the knoll's crescent saturates the rate (u up to 1.6), so P(fall) is
  ``lam_max`` times the length inside it, which does not depend on the details. Tolerance:
  10% of the exact value for the conditional estimate, the binomial interval (z = 3) widened
  by the same 10% for the count.
* (d) the tacking path: the lattice's moves are straight with the heading along the move;
  a robot with yaw inertia turning at a switchback slides sideways (``v_perp``), and the wind
  adds side slip; the rate rises like ``exp((u - 1) / 0.04)``, so P(fall) ~ 1e-4 is set by the
  closest approach to ``u = 1``. At the lattice's 1 m/s the follower's corners multiply the
  hazard by about 10; walking the tack at 0.6 m/s (what a robot that turns would do) brings
  it to about 1.8x the exact value. Tolerance: a factor 3 for the conditional estimate; the
  count (about 1 fall expected in 4000) must be consistent with it and stay far below (a)'s.
"""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from firl_torchrl import keys
from firl_torchrl.envs import TASK_FALL, TASK_SUCCESS, make_env
from firl_torchrl.envs.seeds_terrain import SeedsTerrain
from firl_torchrl.exact.terrain_lattice import (
    OBJECTIVES,
    TerrainLayout,
    path_report,
    solve_terrain,
    terrain_lattice,
)

N_ENVS = 4000


def wilson(k: int, n: int, z: float = 3.0) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n``."""
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return mid - half, mid + half


def follow(env: SeedsTerrain, path: torch.Tensor, speed: float, look: float, gain: float = 8.0):
    """Drive every env along the polyline ``path`` ``[P, 2]`` (pure pursuit, lookahead ``look``
    m, plan speed ``speed`` m/s, slowed while the heading catches up with the path), with a
    model-based force: gravity, curvature and drag compensated, velocity error fed back with
    ``gain`` 1/s (the wind only through the feedback). Returns the fall count, the
    conditional P(fall) and the largest ``u`` each env met."""
    n = env.num_envs
    seg = path[1:] - path[:-1]
    L = seg.norm(dim=-1)
    cum = torch.cat((torch.zeros(1), L.cumsum(0)))
    td = env.reset()
    s_along = torch.zeros(n)
    hazard = torch.zeros(n)
    umax = torch.zeros(n)
    alive = torch.ones(n, dtype=torch.bool)
    fell = torch.zeros(n, dtype=torch.bool)
    ys_slip = []
    for _ in range(env.horizon):
        obs = td["observation"]
        p, v, h = obs[:, 0:2], obs[:, 2:4], obs[:, 6:8]
        a = path[:-1][None]
        tt = (((p[:, None] - a) * seg[None]).sum(-1) / (L * L)[None]).clamp(0, 1)
        d2 = ((p[:, None] - a - tt[..., None] * seg[None]) ** 2).sum(-1)
        arc = cum[:-1][None] + tt * L[None]
        window = (arc >= s_along[:, None] - 0.2) & (arc <= s_along[:, None] + 1.0)
        k = torch.where(window, d2, math.inf).argmin(-1)
        s_along = torch.maximum(s_along, arc.gather(1, k[:, None])[:, 0])
        target_s = (s_along + look).clamp(max=float(cum[-1]))
        j = (torch.searchsorted(cum, target_s) - 1).clamp(0, len(L) - 1)
        target = path[j] + ((target_s - cum[j]) / L[j])[:, None] * seg[j]
        e = target - p
        e = e / e.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        vdes = speed * (h * e).sum(-1, keepdim=True).clamp(0.2, 1.0) * e
        g = env.gradient(p[:, 0], p[:, 1])
        hxx, hxy, hyy = env.terrain.hessian(p[:, 0], p[:, 1])
        curv = hxx * v[:, 0] ** 2 + 2 * hxy * v[:, 0] * v[:, 1] + hyy * v[:, 1] ** 2
        acc = gain * (vdes - v)
        acc = acc + g * (g * acc).sum(-1, keepdim=True)  # M / m times the acceleration
        force = env.mass * (acc + (9.81 + curv)[:, None] * g)
        force = force + env.drag * (v + g * (g * v).sum(-1, keepdim=True))
        force = force - torch.tensor(env.wind)
        td["action"] = (force / env.max_force).clamp(-1.0, 1.0)
        nxt = env.step(td)["next"]
        u = env.last_utilisation
        step = nxt["observation"][:, 2:4].norm(dim=-1) * env.dt
        hazard += torch.where(alive, -torch.log1p(-env.slip_probability(u, step)), 0.0)
        umax = torch.where(alive, torch.maximum(umax, u), umax)
        ys_slip.append(nxt["observation"][alive & (u >= 1.0), 1])
        fell |= alive & nxt[TASK_FALL][:, 0]
        alive &= ~(nxt[TASK_FALL][:, 0] | nxt[TASK_SUCCESS][:, 0])
        td = nxt
        if not alive.any():
            break
    assert not alive.any(), "some envs did not finish the path within the horizon"
    return {
        "falls": int(fell.sum()),
        "conditional": float(1.0 - torch.exp(-hazard).mean()),
        "umax": umax,
        "y_slip": torch.cat(ys_slip),
    }


@pytest.fixture(scope="module")
def exact():
    P = TerrainLayout()
    mdps = {k: terrain_lattice(P, k) for k in ("task", "shaped")}
    out = {}
    for tag in "ad":
        kind, alpha = OBJECTIVES[tag]
        mdp = mdps[kind]
        rep = path_report(mdp, solve_terrain(mdp, alpha).policy)
        out[tag] = (mdp, rep, mdp.info["xy"][rep["cells"]].float())
    return out


def test_straight_climb_matches_the_exact_fall_probability(exact):
    """(a): straight up x = 0 through the knoll's crescent (one cell's sidestep near the goal)."""
    torch.set_num_threads(1)
    mdp, rep, path = exact["a"]
    assert rep["max_abs_x"] <= 0.25
    env = SeedsTerrain(num_envs=N_ENVS, seed=1, start_noise=0.0)
    r = follow(env, path, speed=1.0, look=0.35)
    pf = rep["p_fall"]  # 0.0594
    assert r["conditional"] == pytest.approx(pf, rel=0.10)
    lo, hi = wilson(r["falls"], N_ENVS)
    assert 0.9 * lo <= pf <= 1.1 * hi, (r["falls"], pf)
    # the slip region (u >= 1) is where the lattice's is: the moves with umax >= 1
    cells = torch.tensor(rep["cells"][:-1])
    y = mdp.info["xy"][cells, 1]
    moves = mdp.policy_matrix(solve_terrain(mdp, 1.0).policy).argmax(-1)[cells]
    slip = mdp.info["umax"][cells, moves] >= 1.0
    y0, y1 = float(y[slip].min()), float(y[slip].max()) + mdp.info["layout"].cell
    ys = r["y_slip"]
    assert len(ys) > 0 and ys.min() >= y0 - 0.25 and ys.max() <= y1 + 0.25
    assert float(r["umax"].max()) == pytest.approx(rep["umax"], abs=0.05)


def test_tacking_path_matches_the_exact_fall_probability(exact):
    """(d): the FiRL optimum's tack, walked at 0.6 m/s; never enters the slip region."""
    torch.set_num_threads(1)
    _, rep, path = exact["d"]
    assert rep["switchbacks"] >= 2 and not rep["enters_slip_region"]
    env = SeedsTerrain(num_envs=N_ENVS, seed=1, start_noise=0.0, horizon=1200)
    r = follow(env, path, speed=0.6, look=0.6)
    pf = rep["p_fall"]  # 4.15e-4
    assert pf / 3.0 <= r["conditional"] <= 3.0 * pf, r["conditional"]
    lo, hi = wilson(r["falls"], N_ENVS)
    assert lo <= 3.0 * pf and lo <= r["conditional"] <= hi, (r["falls"], r["conditional"])
    assert hi < 0.1 * exact["a"][1]["p_fall"]
    assert float(r["umax"].max()) < 1.0  # outside the slip region, every env


def test_no_hazard_on_flat_ground_or_at_rest():
    calm = dict(wind=0.0, gust_std=0.0, start_noise=0.0)
    flat = SeedsTerrain(num_envs=64, seed=0, terrain={"grade": 0.0, "knoll_height": 0.0}, **calm)
    # at rest on flat ground: u = 0 and p = 0 exactly
    flat.step(flat.reset().set("action", torch.zeros(64, 2)))
    assert (flat.last_utilisation == 0).all()
    assert (flat.slip_probability(flat.last_utilisation, 0.0) == 0).all()
    # walking straight along the heading on flat ground (no side slip): u = 0, no fall
    td = flat.rollout(100, _constant(0.0, 0.5), break_when_any_done=False)
    assert not td["next", TASK_FALL].any() and (flat.last_utilisation == 0).all()
    assert td["next", keys.QVEL][:, -1, 1].min() > 1.0
    # side slip alone uses the lateral budget: a hard sideways push on flat ground slips
    side = SeedsTerrain(num_envs=1, seed=0, terrain={"grade": 0.0, "knoll_height": 0.0}, **calm)
    side.rollout(20, _constant(1.0, 0.0), break_when_any_done=False)
    assert float(side.last_utilisation[0]) > 0.0
    # at rest on the slope (no exposure) the step's probability is exactly 0
    env = SeedsTerrain(num_envs=8, seed=0, **calm)
    u = env.utilisation(torch.zeros(8), torch.full((8,), 4.0), torch.tensor([[0.0, 1.0]] * 8))
    assert (u > 1).all() and (env.slip_probability(u, 0.0) == 0).all()
    # the lattice's slip region, heading by heading (v_perp = 0)
    P = env.terrain
    xs, ys = torch.meshgrid(torch.linspace(-3, 3, 25), torch.linspace(0, 10, 41), indexing="ij")
    for th in torch.linspace(0, 2 * math.pi, 9)[:-1]:
        e = torch.stack((th.cos(), th.sin())).expand(*xs.shape, 2)
        assert torch.equal(env.utilisation(xs, ys, e) >= 1, P.utilisation(xs, ys, e) >= 1)


def test_physics_keys_follow_the_height_field():
    env = SeedsTerrain(num_envs=256, seed=0)
    td = env.rollout(40, break_when_any_done=False)["next"]
    pos = td[keys.ROOT_POS]
    g = env.terrain.gradient(pos[..., 0], pos[..., 1])
    up, normal, heading = td[keys.UP], td[keys.NORMAL], td[keys.HEADING]
    ones = torch.ones(pos.shape[:-1])
    torch.testing.assert_close(up.norm(dim=-1), ones)
    torch.testing.assert_close(normal.norm(dim=-1), ones)
    torch.testing.assert_close(heading.norm(dim=-1), ones)
    torch.testing.assert_close((up * normal).sum(-1), 0 * ones, atol=1e-5, rtol=0)
    torch.testing.assert_close((heading * normal).sum(-1), 0 * ones, atol=1e-5, rtol=0)
    # up is the steepest ascent: its plan part is parallel to grad h, pointing up
    cross = up[..., 0] * g[..., 1] - up[..., 1] * g[..., 0]
    torch.testing.assert_close(cross, 0 * ones, atol=1e-5, rtol=0)
    assert ((up[..., :2] * g).sum(-1) > 0).all()
    torch.testing.assert_close(pos[..., 2], env.terrain.height(pos[..., 0], pos[..., 1]))
    v = td[keys.BODY_LINVEL]
    torch.testing.assert_close(v[..., 2], (g * v[..., :2]).sum(-1), atol=1e-5, rtol=1e-5)


def test_registered_with_the_layouts_numbers():
    env = make_env("DirectionalTerrain", num_envs=2, seed=0)
    base = env.base_env if hasattr(env, "base_env") else env
    P = TerrainLayout()
    assert (base.start, base.goal, base.goal_radius) == (P.start, P.goal, P.goal_radius)
    assert base.goal_bonus == P.goal_bonus and base.terrain == P
    assert make_env("DirectionalTerrain", slope_deg=12.0).base_env.terrain.grade == (
        pytest.approx(math.tan(math.radians(12.0)))
    )
    env = make_env("DirectionalTerrain", terrain={"mu_lateral": 0.45}, num_envs=2)
    assert env.base_env.terrain.mu_lateral == 0.45
    with pytest.raises(ValueError, match="slope_deg"):
        SeedsTerrain(slope_deg=70.0)
    with pytest.raises(ValueError, match="slip_speed"):
        SeedsTerrain(slip_speed=0.0)


def test_gravity_pulls_downhill_along_the_gradient():
    """No force, no wind, at rest: the first step's acceleration is -G g / (1 + |g|^2)."""
    env = SeedsTerrain(num_envs=1, seed=0, wind=0.0, gust_std=0.0, start_noise=0.0, drag=0.0)
    env.reset()
    env._state[0:2, 0] = torch.tensor([0.7, 3.9])
    td = env.step(TensorDict({"action": torch.zeros(1, 2)}, batch_size=[1]))
    g = env.terrain.gradient(torch.tensor(0.7), torch.tensor(3.9))
    expected = -9.81 * g / (1 + (g * g).sum())
    torch.testing.assert_close(td["next", keys.QVEL][0] / env.dt, expected, atol=1e-4, rtol=1e-4)


def _constant(ax: float, ay: float) -> TensorDictModule:
    a = torch.tensor([ax, ay])
    return TensorDictModule(
        lambda obs: a.expand(*obs.shape[:-1], 2).clone(),
        in_keys=["observation"],
        out_keys=["action"],
    )
