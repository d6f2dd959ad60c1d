"""Training frames/s (collection + PPO updates) on SlopedHopper-12: firl, ppo, plain TorchRL, SB3.

The pipelines run side by side in one run with the same hyperparameters (TorchRL's PPO
MuJoCo recipe: 2048 frames per batch, 10 epochs, minibatch 64, lr 3e-4, one torch thread),
each measurement in a fresh worker process (so each arm's peak resident memory is its own):

* ``plain``: a TorchRL PPO script (``Collector`` + ``GAE`` + ``ClipPPOLoss``, scalar critic,
  ``make_env("SlopedHopper-12")`` without any FiRL transform);
* ``firl``: ``firl_torchrl.recipes.train`` with ``method=firl`` (FinslerTransform shaping,
  monitoring transforms, the nested-CVaR critic (16 tail atoms + V_alpha), NestedCVaR,
  FiRLLoss);
* ``ppo``: ``firl_torchrl.recipes.train`` with ``method=ppo`` (scalar critic, GAE, ClipPPOLoss,
  the monitoring transforms every recipe carries);
* ``ppo+cf``, ``firl+cf``: the same recipes with ``compile=true optim.fused=true``; ``+2w``
  with ``collector=multi`` besides (two collector worker processes, one per core), ``+32envs``
  with 32 envs in one process, see :data:`RECIPES`;
* ``sb3``: Stable-Baselines3's ``PPO("MlpPolicy")`` on the gymnasium id
  ``firl/SlopedHopper-12-v0`` (``firl_torchrl.envs.gym_ids``), one env, ``n_steps=2048``
  (the ``bench`` extra: ``pip install firl-torchrl[bench]``; skipped when SB3 is missing).

Each round runs every pipeline for ``iterations`` measured iterations (after one warm-up
iteration each), alternating which goes first, so that machine load hits them alike; the
table reports the median over rounds and the per-round ratios.

Writes docs/bench_train_throughput.md.
``python benchmarks/train_throughput.py [iterations] [rounds]``.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import torch


def plain_ppo(iterations: int, num_envs: int = 8, fpb: int = 2048) -> float:
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers import SamplerWithoutReplacement
    from torchrl.modules import MLP, ValueOperator
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE

    from firl_torchrl.envs import make_env
    from firl_torchrl.modules import make_tanh_normal_actor

    torch.manual_seed(0)
    env = make_env("SlopedHopper-12", num_envs=num_envs, seed=0)
    obs = env.observation_spec["observation"].shape[-1]
    actor = make_tanh_normal_actor(env.action_spec, in_features=obs)
    critic = ValueOperator(
        MLP(in_features=obs, out_features=1, num_cells=[64, 64]), in_keys=["observation"]
    )
    loss = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=0.2,
        entropy_coeff=0.0,  # the recipes' value (TorchRL's PPO MuJoCo recipe)
        critic_coeff=0.25,
        loss_critic_type="l2",
        normalize_advantage=True,
    )
    gae = GAE(gamma=0.99, lmbda=0.95, value_network=critic)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4, eps=1e-5)
    rb = ReplayBuffer(
        storage=LazyTensorStorage(fpb), sampler=SamplerWithoutReplacement(), batch_size=64
    )
    collector = Collector(
        env, actor, frames_per_batch=fpb, total_frames=-1, auto_register_policy_transforms=False
    )
    stream = iter(collector)
    next(stream)  # warm-up
    t0 = time.perf_counter()
    for _ in range(iterations):
        data = next(stream)
        for _ in range(10):
            with torch.no_grad():
                gae(data)
            rb.empty()
            rb.extend(data.reshape(-1))
            for _ in range(fpb // 64):
                out = loss(rb.sample())
                (out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]).backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), 0.5)
                optim.step()
                optim.zero_grad()
        collector.update_policy_weights_()
    dt = time.perf_counter() - t0
    collector.shutdown()
    return iterations * fpb / dt


#: recipe arms: name -> (method, hydra overrides); "+cf": compile=true (the minibatch loss's
#: forward and backward compiled, firl_torchrl.recipes.train.compile_loss; its compile time
#: falls in the warm-up iteration) and optim.fused=true (torch's fused Adam); "+2w":
#: collector=multi (a MultiSyncCollector with two worker processes, one per core, of 4 envs
#: each: the same 8 envs as the other arms); "+32envs": 32 envs in one process (64 steps
#: per env per batch instead of 256)
RECIPES = {
    "ppo": ("ppo", []),
    "firl": ("firl", []),
    "ppo+cf": ("ppo", ["compile=true", "optim.fused=true"]),
    "firl+cf": ("firl", ["compile=true", "optim.fused=true"]),
    "firl+cf+32envs": ("firl", ["compile=true", "optim.fused=true", "task.num_envs=32"]),
    "ppo+cf+2w": ("ppo", ["compile=true", "optim.fused=true", "collector=multi"]),
    "firl+cf+2w": ("firl", ["compile=true", "optim.fused=true", "collector=multi"]),
}


def firl_recipe(
    iterations: int, num_envs: int = 8, method: str = "firl", overrides: tuple = ()
) -> float:
    from firl_torchrl.recipes import compose, train

    with tempfile.TemporaryDirectory() as d:
        cfg = compose(
            [
                f"method={method}",
                "task=SlopedHopper-12",
                f"task.num_envs={num_envs}",
                f"max_iterations={iterations + 1}",
                f"run_dir={d}",
                "progress=false",
                "checkpoint.every=1000",
                *overrides,
            ]
        )
        res = train(cfg)
    rows = res.history[1:]  # the first iteration is the warm-up
    return sum(r["frames"] - p["frames"] for p, r in zip(res.history, rows)) / sum(
        (r["frames"] - p["frames"]) / r["fps"] for p, r in zip(res.history, rows)
    )


def make_sb3_ppo():
    """SB3's ``PPO("MlpPolicy")`` on ``firl/SlopedHopper-12-v0`` (one env), the MuJoCo PPO
    hyperparameters (2048 steps per rollout, 10 epochs of minibatch 64, lr 3e-4), CPU."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    env = make_vec_env("firl_torchrl.envs.gym_ids:firl/SlopedHopper-12-v0", n_envs=1, seed=0)
    return PPO(
        "MlpPolicy",
        env,
        n_steps=2048,
        batch_size=64,
        n_epochs=10,
        learning_rate=3e-4,
        device="cpu",
        seed=0,
        verbose=0,
    )


def sb3_ppo(iterations: int) -> float:
    """SB3 PPO frames/s over ``iterations`` rollouts of 2048 frames, after one warm-up."""
    model = make_sb3_ppo()
    model.learn(2048)  # warm-up
    t0 = time.perf_counter()
    model.learn(2048 * iterations, reset_num_timesteps=False)
    return 2048 * iterations / (time.perf_counter() - t0)


def _measure(name: str, iterations: int) -> tuple[float, float]:
    """``(frames/s, peak RSS in MiB)`` of one pipeline, in this (fresh worker) process."""
    import resource

    torch.set_num_threads(1)
    if name == "plain":
        fps = plain_ppo(iterations)
    elif name == "sb3":
        fps = sb3_ppo(iterations)
    else:
        method, overrides = RECIPES[name]
        num_envs = 4 if "collector=multi" in overrides else 8  # 8 envs in all
        n = [o for o in overrides if o.startswith("task.num_envs=")]
        if n:  # an arm that sets its own number of envs
            num_envs, overrides = int(n[0].split("=")[1]), [o for o in overrides if o not in n]
        fps = firl_recipe(iterations, num_envs, method=method, overrides=tuple(overrides))
    return fps, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main(iterations: int = 3, rounds: int = 3) -> None:
    import importlib.util
    import multiprocessing as mp
    import os
    import statistics
    from concurrent.futures import ProcessPoolExecutor

    names = ["plain", *RECIPES]
    if importlib.util.find_spec("stable_baselines3") is not None:
        names.append("sb3")
    else:
        print("stable-baselines3 is not installed (pip install firl-torchrl[bench]): no sb3 arm")
    load_before = os.getloadavg()
    runs: dict[str, list[float]] = {n: [] for n in names}
    rss: dict[str, float] = {n: 0.0 for n in names}
    ctx = mp.get_context("spawn")
    for r in range(rounds):
        order = names if r % 2 == 0 else names[::-1]
        for name in order:
            with ProcessPoolExecutor(1, mp_context=ctx) as pool:
                fps, peak = pool.submit(_measure, name, iterations).result()
            runs[name].append(fps)
            rss[name] = max(rss[name], peak)
        print(f"round {r + 1}/{rounds}: " + ", ".join(f"{n} {runs[n][-1]:.0f}" for n in names))
    med = {n: statistics.median(v) for n, v in runs.items()}
    load_after = os.getloadavg()
    label = {
        "plain": "plain TorchRL PPO (ClipPPOLoss + GAE)",
        "ppo": "ppo recipe (scalar critic, GAE, ClipPPOLoss, monitoring transforms)",
        "firl": "firl recipe (FinslerTransform + nested-CVaR critic + NestedCVaR + FiRLLoss)",
        "sb3": "Stable-Baselines3 PPO (MlpPolicy, firl/SlopedHopper-12-v0, 1 env)",
        "ppo+cf": "ppo recipe, compile=true, optim.fused=true",
        "firl+cf": "firl recipe, compile=true, optim.fused=true",
        "firl+cf+32envs": "firl recipe, compile=true, optim.fused=true, 32 envs",
        "ppo+cf+2w": "ppo recipe, compile + fused, collector=multi (2 workers x 4 envs)",
        "firl+cf+2w": "firl recipe, compile + fused, collector=multi (2 workers x 4 envs)",
    }
    rows = [f"| {label[n]} | {med[n]:.0f} | {rss[n]:.0f} |" for n in names]
    ratios = []
    pairs = [("firl", "plain"), ("firl", "sb3"), ("ppo", "sb3")]
    pairs += [(n, "sb3") for n in RECIPES if "+" in n]
    for a, b in pairs:
        if a in med and b in med:
            per = ", ".join(f"{x / y:.2f}" for x, y in zip(runs[a], runs[b]))
            ratios.append(f"| {a} / {b} | {med[a] / med[b]:.2f} | per round: {per} |")
    fmt = ", ".join(f"{v:.2f}" for v in load_before)
    fmt_after = ", ".join(f"{v:.2f}" for v in load_after)
    text = (
        "# Training throughput: firl, ppo, plain TorchRL PPO and SB3 PPO (SlopedHopper-12)\n\n"
        f"`python benchmarks/train_throughput.py {iterations} {rounds}` — collection + updates, "
        "2048 frames per batch (the TorchRL pipelines: 8 batched envs; SB3: one env), 10 epochs "
        "of minibatch 64, lr 3e-4, one torch thread, CPU; each measurement in a fresh worker "
        f"process, {rounds} rounds of {iterations} iterations each after one warm-up iteration "
        f"(order alternating), median over rounds. Load average (1, 5, 15 min; 2 shared cores) "
        f"{fmt} before, {fmt_after} after.\n\n"
        "| pipeline | frames/s (median) | peak RSS (MiB) |\n| --- | ---: | ---: |\n"
        + "\n".join(rows)
        + "\n\n| ratio | median | |\n| --- | ---: | --- |\n"
        + "\n".join(ratios)
        + "\n\nGoals (issue 11): firl / sb3 >= 2.0 and ppo / sb3 >= 2.0, measured in one run.\n"
    )
    print(text)
    out = Path(__file__).resolve().parent.parent / "docs" / "bench_train_throughput.md"
    out.write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
