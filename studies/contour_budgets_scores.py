"""Score trained policies under one method's training objective: mean and static CVaR of the return.

Which policy does a method's objective prefer? Each run folder's actor is rolled out
deterministically on the training env of ``--method`` (its reward shaping included) for
``--episodes`` episodes (one per env, the first episode of each), and the discounted return
``sum_t gamma^t r_t`` of the shaped reward and of the task reward is reduced to its mean
and its **static** CVaR_alpha (the worst alpha-fraction of the episodes' discounted returns,
``firl_torchrl.risk.cvar``). A risk-neutral method should converge to the larger mean.

Static is not nested. ``firl`` and ``dist_ppo`` optimise the *nested* CVaR (the CVaR of each
step's randomness, compounded; ``firl_torchrl.objectives.nested``), which is not a function
of the episode returns and cannot be read off rollouts. It is computed exactly on a lattice
model: ``TabularMDP.evaluate(policy, ...)["nested_value"]`` (``studies/directional_exact.py``
prints both, static and nested, for the exact optima of DirectionalTerrain-contour). This
script does not score nested CVaR; its columns say "static".

``python studies/contour_budgets_scores.py RUN_DIR [RUN_DIR ...] [--method firl]
[--task DirectionalTerrain] [--episodes 500] [--alpha 0.1] [--seed 123]``
"""

from __future__ import annotations

import argparse

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from firl_torchrl.recipes import compose, graph
from firl_torchrl.recipes.compare import load_actor
from firl_torchrl.risk import cvar


def score(run_dir: str, cfg, episodes: int, alpha: float, seed: int) -> dict[str, float]:
    """Falls and mean / CVaR_alpha of the discounted shaped and task returns of one run."""
    actor, _ = load_actor(run_dir)
    env = graph.make_env_factory(cfg, seed)()
    horizon = int(env.base_env.horizon) if hasattr(env.base_env, "horizon") else 1000
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        td = env.rollout(horizon, actor, break_when_any_done=False)
    nxt = td["next"]
    done = nxt["done"].squeeze(-1).float()
    first_episode = (done.cumsum(-1) - done) == 0  # up to and including the first done
    discount = float(cfg.ppo.gamma) ** torch.arange(done.shape[-1], dtype=torch.float32)
    out = {"fall": float((nxt["task", "fall"].squeeze(-1) & first_episode).any(-1).float().mean())}
    for name, key in (("shaped", "reward"), ("task", "task_reward")):
        if key not in nxt.keys():
            key = "reward"  # an unshaped method: the reward is the task reward
        ret = (nxt[key].squeeze(-1) * first_episode * discount).sum(-1)
        out[f"{name}_mean"] = float(ret.mean())
        out[f"{name}_cvar"] = float(cvar(ret, alpha, tail="lower"))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--method", default="firl")
    parser.add_argument("--task", default="DirectionalTerrain")
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--alpha", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=123)
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    cfg = compose([f"method={args.method}", f"task={args.task}", f"task.num_envs={args.episodes}"])
    a = args.alpha
    print(
        f"| run | falls | {args.method} return: mean | static CVaR_{a} | task return: mean "
        f"| static CVaR_{a} |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for run in args.runs:
        s = score(run, cfg, args.episodes, a, args.seed)
        print(
            f"| {run} | {s['fall']:.3f} | {s['shaped_mean']:.3f} | {s['shaped_cvar']:.3f} | "
            f"{s['task_mean']:.3f} | {s['task_cvar']:.3f} |"
        )


if __name__ == "__main__":
    main()
