"""Training frames/s (collection + PPO updates) on SlopedHopper-12: firl vs plain TorchRL PPO.

Both pipelines run side by side in this process with the same hyperparameters (TorchRL's PPO
MuJoCo recipe: 2048 frames per batch, 10 epochs, minibatch 64, one torch thread):

* ``plain``: a TorchRL PPO script (``Collector`` + ``GAE`` + ``ClipPPOLoss``, scalar critic,
  ``make_env("SlopedHopper-12")`` without any FiRL transform);
* ``firl``: ``firl_torchrl.recipes.train`` with ``method=firl`` (FinslerTransform shaping,
  monitoring transforms, the nested-CVaR critic (16 tail atoms + V_alpha), NestedCVaR,
  FiRLLoss).

Each round runs both pipelines for ``iterations`` measured iterations (after one warm-up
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


def firl_recipe(iterations: int, num_envs: int = 8) -> float:
    from firl_torchrl.recipes import compose, train

    with tempfile.TemporaryDirectory() as d:
        cfg = compose(
            [
                "method=firl",
                "task=SlopedHopper-12",
                f"task.num_envs={num_envs}",
                f"max_iterations={iterations + 1}",
                f"run_dir={d}",
                "progress=false",
                "checkpoint.every=1000",
            ]
        )
        res = train(cfg)
    rows = res.history[1:]  # the first iteration is the warm-up
    return sum(r["frames"] - p["frames"] for p, r in zip(res.history, rows)) / sum(
        (r["frames"] - p["frames"]) / r["fps"] for p, r in zip(res.history, rows)
    )


def main(iterations: int = 3, rounds: int = 3) -> None:
    import os
    import statistics

    torch.set_num_threads(1)
    load_before = os.getloadavg()[0]
    runs: dict[str, list[float]] = {"plain": [], "firl": []}
    for r in range(rounds):
        order = ("plain", "firl") if r % 2 == 0 else ("firl", "plain")
        for name in order:
            fps = plain_ppo(iterations) if name == "plain" else firl_recipe(iterations)
            runs[name].append(fps)
        print(f"round {r + 1}/{rounds}: plain {runs['plain'][-1]:.0f}, firl {runs['firl'][-1]:.0f}")
    plain, firl = statistics.median(runs["plain"]), statistics.median(runs["firl"])
    ratio = firl / plain
    per_round = ", ".join(f"{f / p:.2f}" for p, f in zip(runs["plain"], runs["firl"]))
    load = f"load average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after"
    text = (
        "# Training throughput: FiRL vs plain TorchRL PPO (SlopedHopper-12)\n\n"
        f"`python benchmarks/train_throughput.py {iterations} {rounds}` — collection + updates, "
        "2048 frames per batch from 8\nbatched envs, 10 epochs of minibatch 64, one torch thread, "
        f"CPU, both in one process, {rounds} rounds of\n{iterations} iterations each (order "
        f"alternating), median over rounds; {load}.\n\n"
        "| pipeline | frames/s (median) |\n| --- | --- |\n"
        f"| plain TorchRL PPO (ClipPPOLoss + GAE) | {plain:.0f} |\n"
        f"| firl recipe (FinslerTransform + nested-CVaR critic + NestedCVaR + FiRLLoss) | {firl:.0f} |\n"
        f"| ratio firl / plain | {ratio:.2f} (per round: {per_round}) |\n\n"
        "Goal: ratio >= 0.9. Reference on this machine (issue): TorchRL PPO MuJoCo recipe ~600 frames/s\n"
        "on Hopper-v5, CleanRL ~1,170, Stable-Baselines3 ~1,500.\n"
    )
    print(text)
    out = Path(__file__).resolve().parent.parent / "docs" / "bench_train_throughput.md"
    out.write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
