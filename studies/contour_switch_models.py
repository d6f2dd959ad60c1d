"""Where the exact optimum of DirectionalTerrain-contour switches paths, over lattice models.

``contour_alpha.py`` compares the learner with one lattice model (cell 0.25 m, one speed,
2 m/s per axis, 8 moves). This script asks how much that model's switch depends on its
choices: for each model of :data:`MODELS` (cell, speed, ``reach``: moves of up to ``reach``
cells per axis in the same time, i.e. a choice of speed up to ``reach * speed`` per axis;
``firl_torchrl.exact.directional_lattice``) it prints

* ``k``: env steps per move (the nested CVaR is taken once per move; the learner takes one
  per env step, ``k = 1``);
* the mean optimum's P(fall) (the learned crossing policies fall at 0.07-0.18 in 300
  deterministic episodes, most at 0.12-0.15);
* the switch: the largest alpha (to 0.005) whose optimum detours and the smallest that
  crosses, by bisection on whether the optimum's P(fall) is 0 (only a move through the disc
  can slip, so P(fall) > 0 is "crosses" whatever the move's length);
* the optimum's path at alpha 0.5, and its margin there and at 0.25: its nested value minus
  that (at the same alpha) of the other path's representative, the alpha-1 optimum (crosses) or the alpha-0.1 one
  (detours); an upper bound on the margin over every policy of the other path.

It writes ``docs/contour_switch_models.csv`` and ``docs/img/contour_switch_models.png`` (the
switch against ``k``). ``--probe RUN_DIR ...`` instead measures trained runs of
``studies/premium_head.py``: their deterministic policy's speed (128 robots, 400 steps, the
task's evaluation starts), the env steps it spends in the disc per first episode and the
fall chance ``1 - (1 - slip_prob)^n`` those steps give.

    python studies/contour_switch_models.py [--fine] [--probe RUN_DIR ...]
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import torch

from firl_torchrl.exact.directional_lattice import directional_lattice

ROOT = Path(__file__).resolve().parents[1]

#: (cell m, speed m/s per axis of a one-cell move, reach cells): the model of contour_alpha.py
#: first, then finer cells, other speeds and speed choice
MODELS = (
    (0.25, 2.0, 1),
    (0.125, 2.0, 1),
    (0.25, 1.5, 1),
    (0.25, 1.0, 2),
    (0.25, 1.1, 2),
    (0.25, 1.2, 2),
    (0.25, 0.7, 3),
    (0.25, 0.8, 3),
    (0.25, 0.9, 3),
    (0.25, 1.0, 3),
    (0.25, 0.45, 6),
    (0.25, 0.5, 6),
    (0.25, 0.55, 6),
    (0.25, 0.375, 8),
    (0.125, 0.5, 6),
)
#: the slow ones (minutes each): the same speeds at finer cells, fewer env steps per move
FINE = ((0.125, 0.25, 12), (0.0625, 0.5, 6))


def _model(cell: float, speed: float, reach: int):
    return directional_lattice(cell=cell, speed=speed, reach=reach, reward="shaped")


def _solver(mdp):
    """``alpha -> (solution, P(fall), nested value)`` of ``mdp``, each alpha solved once."""
    g, memo = mdp.info["gamma"], {}

    def solve(alpha: float) -> tuple:
        if alpha not in memo:
            res = mdp.solve(g, alpha, tol=1e-9)
            ev = mdp.evaluate(res, g, episodes=1, alpha=alpha)
            memo[alpha] = (res, float(ev["fall"]), float(ev["nested_value"]))
        return memo[alpha]

    return solve


def _margin(mdp, solve, alpha: float) -> float:
    """The optimum's nested value at ``alpha`` minus the other path's representative's."""
    _, fall, value = solve(alpha)
    other = solve(0.1 if fall > 0 else 1.0)[0]
    g = mdp.info["gamma"]
    return value - float(mdp.evaluate(other, g, episodes=1, alpha=alpha)["nested_value"])


def switch(solve, lo: float = 0.05, hi: float = 1.0, tol: float = 0.005) -> tuple | None:
    """``(a, b)``: the optimum detours at ``a`` and crosses at ``b``, ``b - a <= tol``; ``None``
    when it does not cross at ``hi`` or detours nowhere down to ``lo``."""
    crosses = lambda a: solve(a)[1] > 0  # noqa: E731
    if crosses(lo) or not crosses(hi):
        return None
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if crosses(mid) else (mid, hi)
    return lo, hi


def row(cell: float, speed: float, reach: int) -> dict:
    t0 = time.time()
    mdp = _model(cell, speed, reach)
    solve = _solver(mdp)
    sw = switch(solve)
    return {
        "cell": cell,
        "speed": speed,
        "reach": reach,
        "max_speed_per_axis": round(reach * speed, 3),
        "steps_per_move": round(mdp.info["steps_per_move"], 3),
        "actions": mdp.num_actions,
        "mean_opt_fall": round(solve(1.0)[1], 4),
        "detours_at": None if sw is None else round(sw[0], 4),
        "crosses_at": None if sw is None else round(sw[1], 4),
        "path_0.5": "crosses" if solve(0.5)[1] > 0 else "detours",
        "margin_0.5": round(_margin(mdp, solve, 0.5), 4),
        "margin_0.25": round(_margin(mdp, solve, 0.25), 4),
        "solve_s": round(time.time() - t0, 1),
    }


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    pts = [r for r in rows if r["crosses_at"] is not None]
    sc = ax.scatter(
        [r["steps_per_move"] for r in pts],
        [0.5 * (r["detours_at"] + r["crosses_at"]) for r in pts],
        c=[r["max_speed_per_axis"] for r in pts],
        cmap="viridis",
        s=40,
    )
    fig.colorbar(sc, ax=ax, label="fastest speed per axis (m/s)")
    ax.axhspan(0.25, 0.5, color="tab:red", alpha=0.12, label="FiRL's switch at 4x budget")
    ax.set_xlabel("env steps per move (k; the learner decides every step, k = 1)")
    ax.set_ylabel("alpha where the exact optimum switches")
    ax.set_title("DirectionalTerrain-contour: the exact switch over lattice models")
    ax.set_xlim(left=0)
    ax.set_ylim(0, 1)
    ax.legend(loc="lower left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


@torch.no_grad()
def probe(run_dir: str, steps: int = 400, envs: int = 128) -> dict:
    """Speed and disc exposure of the deterministic policy of a trained run."""
    from omegaconf import OmegaConf
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from firl_torchrl.envs import make_env
    from firl_torchrl.recipes.checkpoint import load_checkpoint
    from firl_torchrl.recipes.train import build_modules
    from premium_head import contour_base

    ck = load_checkpoint(run_dir)
    cfg = OmegaConf.create(ck["config"])
    actor, _, loss, _ = build_modules(cfg, 0)
    loss.load_state_dict(ck["loss"])
    env = make_env(
        cfg.task.id,
        num_envs=envs,
        seed=30000,
        **OmegaConf.to_container(cfg.task.env_kwargs, resolve=True),
    )
    base = contour_base(env)
    (cx, cy), r, ps = base.slip_center, float(base.slip_radius), float(base.slip_prob)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(steps, actor, break_when_any_done=False)
    env.close()
    obs = td["next", "observation"]
    done = td["next", "done"].squeeze(-1)
    last = torch.where(done.any(1), done.float().argmax(1), done.shape[1] - 1)
    alive = torch.arange(done.shape[1])[None] <= last[:, None]  # the first episode
    x, y, vx, vy = obs[..., 0], obs[..., 1], obs[..., 2], obs[..., 3]
    inside = (torch.hypot(x - cx, y - cy) < r) & alive
    speed = torch.hypot(vx, vy)
    n_in = inside.sum(1).double()
    return {
        "run": run_dir,
        "speed_mean": round(float(speed[alive].mean()), 3),
        "vx_mean": round(float(vx[alive].mean()), 3),
        "abs_vy_mean": round(float(vy[alive].abs().mean()), 3),
        "speed_in_disc": round(float(speed[inside].mean()), 3) if inside.any() else None,
        "disc_steps": round(float(n_in.mean()), 2),
        "fall_from_disc_steps": round(float((1 - (1 - ps) ** n_in).mean()), 4),
        "episode_steps": round(float(last.double().mean() + 1), 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fine", action="store_true", help="add the slow models (FINE)")
    ap.add_argument("--probe", nargs="+", help="measure these trained runs instead")
    ap.add_argument("--csv", default=str(ROOT / "docs" / "contour_switch_models.csv"))
    ap.add_argument("--png", default=str(ROOT / "docs" / "img" / "contour_switch_models.png"))
    a = ap.parse_args()
    if a.probe:
        for d in a.probe:
            print(probe(d), flush=True)
        return
    torch.set_num_threads(1)
    rows = []
    cols = (
        "| cell (m) | speed | reach | fastest per axis | k | mean optimum P(fall) | "
        "detours at | crosses at | optimum at 0.5 | its margin | margin at 0.25 |"
    )
    print(cols)
    print("|---" * 11 + "|")
    for cell, speed, reach in MODELS + (FINE if a.fine else ()):
        rw = row(cell, speed, reach)
        rows.append(rw)
        print(
            f"| {cell} | {speed} | {reach} | {rw['max_speed_per_axis']} | "
            f"{rw['steps_per_move']} | {rw['mean_opt_fall']:.3f} | {rw['detours_at']} | "
            f"{rw['crosses_at']} | {rw['path_0.5']} | {rw['margin_0.5']:.3f} | "
            f"{rw['margin_0.25']:.3f} |",
            flush=True,
        )
    with open(a.csv, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    figure(rows, Path(a.png))
    print(f"wrote {a.csv} and {a.png}", file=sys.stderr)


if __name__ == "__main__":
    main()
