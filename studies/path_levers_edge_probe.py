"""Where FiRL's crossing policies pass the slip disc on DirectionalTerrain-contour, and what their
critic and head see there (docs/risk_measurements.md, "Levers on the path").

For each trained ``method=firl`` run (its checkpoint) on ``DirectionalTerrain-contour``:

* **lateral**: where the robots pass the disc's centre line ``x = slip_center_x`` (128 robots x
  300 steps, deterministic and stochastic policy, evaluation seed 40000): the mean lateral
  offset and the median ``|y|``;
* **edge**: ``p_hat / slip_prob`` and the mean ``kappa`` at the visited pairs (stochastic, seed
  50000), binned by the next position's distance from the disc's centre (the truth is
  ``slip_prob`` inside the radius, 0 outside);
* **outward**: the correlation between the outward part of the lateral action noise,
  ``eps_y = (atanh(a_y) - loc_y) / scale_y`` signed away from the centre line, and the
  advantage of ``RiskPremiumGAE`` on the trained critic (256 robots x 300 stochastic steps,
  seed 60000; robots within 1.6 m of the disc's centre), in bins of ``x``;
* **value**: the learned ``V`` of a robot at ``x`` = 3.0 and 3.5 m moving +x at 1.5 m/s, at
  lateral offsets 0 to -1.5 m.

``--track``: instead, the deterministic policy's 64 robots over 400 steps (seed 123): their
mean position and speed at a few steps (respawned robots included) and where the falls happen
(a stalled policy's readout).

    python studies/path_levers_edge_probe.py [--track] <run dir> [<run dir> ...]
"""

from __future__ import annotations

import sys

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from firl_torchrl.envs import make_env
from firl_torchrl.recipes.checkpoint import load_checkpoint
from firl_torchrl.recipes.train import build_modules
from firl_torchrl.risk.premium import two_point_kappa

EDGES = (0.0, 0.25, 0.5, 0.75, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0)
X_BINS = ((2.0, 3.0), (3.0, 3.5), (3.5, 4.0), (4.0, 4.5))
OFFSETS = (0.0, -0.25, -0.5, -0.75, -1.0, -1.25, -1.5)


def _load(run: str):
    ck = load_checkpoint(run)
    cfg = OmegaConf.create(ck["config"])
    actor, critic, loss, est = build_modules(cfg, 0)
    loss.load_state_dict(ck["loss"])
    return cfg, actor, loss, est


def _env(cfg, envs: int, seed: int):
    env = make_env(
        cfg.task.id,
        num_envs=envs,
        seed=seed,
        **OmegaConf.to_container(cfg.task.env_kwargs, resolve=True),
    )
    base = env
    while not hasattr(base, "slip_center") and hasattr(base, "base_env"):
        base = base.base_env
    return env, base


@torch.no_grad()
def probe(run: str) -> list[str]:
    cfg, actor, loss, est = _load(run)
    lines = []
    # lateral offset at the centre line
    env, base = _env(cfg, 128, 40000)
    cx, cy = (float(v) for v in base.slip_center)
    r, ps = float(base.slip_radius), float(base.slip_prob)
    row = []
    for et in (ExplorationType.DETERMINISTIC, ExplorationType.RANDOM):
        with set_exploration_type(et):
            o = env.rollout(300, actor, break_when_any_done=False)["observation"]
        o = o.reshape(-1, o.shape[-1])
        y = o[(o[:, 0] - cx).abs() < 0.1, 1] - cy
        row.append(
            f"{et.name.lower()}: mean y {float(y.mean()):+.2f}, median |y| {float(y.abs().median()):.2f}"
        )
    lines.append("lateral at x = slip centre: " + "; ".join(row))
    env.close()
    # p_hat and kappa across the edge
    env, _ = _env(cfg, 128, 50000)
    with set_exploration_type(ExplorationType.RANDOM):
        td = env.rollout(300, actor, break_when_any_done=False).reshape(-1)
    env.close()
    pairs = TensorDict({"observation": td["observation"], "action": td["action"]}, td.batch_size)
    with torch.no_grad():
        h = loss.critic_network.head(pairs)
    keys = loss.critic_network.head_keys
    p = torch.sigmoid(h.get(keys[0])).squeeze(-1)
    kappa = two_point_kappa(p, h.get(keys[2]).squeeze(-1), h.get(keys[1]).squeeze(-1), est.alpha)
    nxt = td["next", "observation"][:, :2]
    d = torch.hypot(nxt[:, 0] - cx, nxt[:, 1] - cy)
    row = []
    for lo, hi in zip(EDGES[:-1], EDGES[1:]):
        m = (d >= lo) & (d < hi)
        if m.sum() > 20:
            row.append(
                f"[{lo:g}, {hi:g}) m: p/slip {float(p[m].mean()) / ps:.2f}, kappa {float(kappa[m].mean()):.3f}"
            )
    lines.append("edge: " + "; ".join(row))
    # the outward signal in the advantage
    env, _ = _env(cfg, 256, 60000)
    with set_exploration_type(ExplorationType.RANDOM):
        td = env.rollout(300, actor, break_when_any_done=False)
    env.close()
    est(td, **loss.target_estimator_kwargs())
    o = td["observation"]
    eps = (torch.atanh(td["action"].clamp(-0.999999, 0.999999)) - td["loc"]) / td["scale"]
    adv = td["advantage"].squeeze(-1)
    x, y = o[..., 0], o[..., 1] - cy
    side = torch.sign(y[(x > cx - 0.5) & (x < cx + 0.5)].mean())
    row = []
    for lo, hi in X_BINS:
        m = (x >= lo) & (x < hi) & (torch.hypot(x - cx, y) < r + 0.6)
        c = torch.corrcoef(torch.stack([-side * eps[..., 1][m], adv[m]]))[0, 1]
        row.append(f"x [{lo:g}, {hi:g}): corr {float(c):+.3f} (n {int(m.sum())})")
    lines.append("outward eps_y against the advantage: " + "; ".join(row))
    # V across the lateral offset
    gx, gy = (float(v) for v in base.goal)
    ys = torch.tensor(OFFSETS) + cy
    n = len(ys)
    for x0 in (3.0, 3.5):
        xs = torch.full((n,), x0)
        obs = torch.stack(
            [
                xs,
                ys,
                torch.full((n,), 1.5),
                torch.zeros(n),
                gx - xs,
                gy - ys,
                torch.ones(n),
                torch.zeros(n),
            ],
            -1,
        )
        with torch.no_grad():
            v = loss.critic_network(TensorDict({"observation": obs}, [n]))["state_value"].squeeze(
                -1
            )
        lines.append(
            f"V at x = {x0:g}, y = {', '.join(f'{o:g}' for o in OFFSETS)}: "
            + " ".join(f"{float(t):.2f}" for t in v)
        )
    return lines


@torch.no_grad()
def track(run: str, steps: int = 400) -> list[str]:
    cfg, actor, loss, est = _load(run)
    env, base = _env(cfg, 64, 123)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(steps, actor, break_when_any_done=False)
    env.close()
    obs = td["observation"]
    lines = []
    for t in (0, 20, 50, 100, 150, 200, 300):
        if t < obs.shape[1]:
            pos, vel = obs[:, t, :2].mean(0), obs[:, t, 2:4].norm(dim=-1).mean()
            lines.append(
                f"t {t}: mean position ({float(pos[0]):.2f}, {float(pos[1]):.2f}), speed {float(vel):.2f}"
            )
    fall = td["next", "task", "fall"].squeeze(-1)
    ends = int(td["next", "done"].sum())
    idx = fall.nonzero()
    if len(idx):
        d = (obs[idx[:, 0], idx[:, 1], :2] - torch.tensor(base.slip_center)).norm(dim=-1)
        lines.append(
            f"falls {len(idx)} of {ends} episode ends; distance from the disc's centre at a fall: max {float(d.max()):.2f} m"
        )
    else:
        lines.append(f"no fall in {ends} episode ends")
    return lines


if __name__ == "__main__":
    torch.set_num_threads(1)
    args = sys.argv[1:]
    fn = track if args and args[0] == "--track" else probe
    for run in args[1:] if fn is track else args:
        print(run)
        for line in fn(run):
            print("  " + line, flush=True)
