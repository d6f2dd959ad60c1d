"""The premium's branch means against their own targets at the visited pairs inside the slip disc.

The head's premium inside the disc is ``kappa = two_point_kappa(p_hat, y_event_hat,
y_other_hat, alpha)``; with ``p_hat`` calibrated (``studies/premium_head.py``) it still
reads -0.05 to -0.12 per step against about -0.13 exact. This probe splits that gap. For a
trained ``method=firl`` run (its checkpoint) it rolls out 128 robots x 200 steps of the
stochastic policy on ``DirectionalTerrain-contour`` and, at the pairs whose next position lies
in the disc, compares

* ``p_hat`` with ``slip_prob`` (the env's law);
* ``y_event_hat`` with the mean one-step target ``y = r + gamma (1 - terminated) V'(x')`` of the
  pairs that fell, and ``y_other_hat`` with that of the pairs that did not (``V'``: the target
  critic, as the estimator reads it);
* the head's ``kappa`` with the premium of the same closed form on the true ``p`` and the
  empirical branch means.

    python studies/path_levers_branches.py <run dir> [<run dir> ...]
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from firl_torchrl.risk.premium import two_point_kappa

sys.path.insert(0, str(Path(__file__).resolve().parent))
from path_levers_edge_probe import _env, _load  # noqa: E402  (the sibling script's run loader)


@torch.no_grad()
def branches(run_dir: str, seed: int = 0, steps: int = 200, envs: int = 128) -> dict:
    cfg, actor, loss, est = _load(run_dir)
    alpha = float(est.alpha)
    gamma = float(cfg.ppo.gamma)
    env, base = _env(cfg, envs, 30000 + seed)
    cx, cy = (float(v) for v in base.slip_center)
    r, ps = float(base.slip_radius), float(base.slip_prob)
    with set_exploration_type(ExplorationType.RANDOM):
        td = env.rollout(steps, actor, break_when_any_done=False)
    env.close()
    td = td.reshape(-1)
    nxt = td["next", "observation"][:, :2]
    inside = torch.hypot(nxt[:, 0] - cx, nxt[:, 1] - cy) < r
    td = td[inside]
    head_critic = (
        loss.target_critic_network
        if getattr(est, "premium_params", "online") == "target"
        else loss.critic_network
    )
    pairs = TensorDict({"observation": td["observation"], "action": td["action"]}, td.batch_size)
    with torch.no_grad():
        h = head_critic.head(pairs)
    keys = loss.critic_network.head_keys
    p_hat = torch.sigmoid(h.get(keys[0])).squeeze(-1)
    y_other_hat, y_event_hat = (h.get(k).squeeze(-1) for k in keys[1:])
    with torch.no_grad():
        v_next = loss.target_critic_network(
            TensorDict({"observation": td["next", "observation"]}, td.batch_size)
        )["state_value"].squeeze(-1)
    term = td["next", "terminated"].squeeze(-1).float()
    y = td["next", "reward"].squeeze(-1) + gamma * (1 - term) * v_next
    fell = td["next", "task", "fall"].squeeze(-1)
    ye, yo = y[fell].mean(), y[~fell].mean()
    kappa_hat = two_point_kappa(p_hat, y_event_hat, y_other_hat, alpha)
    kappa_emp = two_point_kappa(torch.tensor(ps), ye, yo, alpha)
    return {
        "pairs_inside": int(inside.sum()),
        "falls_inside": int(fell.sum()),
        "p_hat_over_slip_prob": float(p_hat.mean() / ps),
        "y_event_hat": float(y_event_hat.mean()),
        "y_event_target": float(ye),
        "y_other_hat": float(y_other_hat.mean()),
        "y_other_target": float(yo),
        "gap_hat": float((y_other_hat - y_event_hat).mean()),
        "gap_target": float(yo - ye),
        "kappa_hat": float(kappa_hat.mean()),
        "kappa_true_p_empirical_branches": float(kappa_emp),
    }


if __name__ == "__main__":
    torch.set_num_threads(1)
    for run in sys.argv[1:]:
        out = branches(run)
        print(run, {k: round(v, 4) if isinstance(v, float) else v for k, v in out.items()})
