"""Training frames/s (collection + PPO updates) on SlopedHopper-12: firl, ppo, plain TorchRL, SB3.

The pipelines run side by side in one run with the same hyperparameters (TorchRL's PPO
MuJoCo recipe: 2048 frames per batch, 10 epochs, minibatch 64, lr 3e-4, one torch thread),
each measurement in a fresh worker process (so each arm's peak resident memory is its own):

* ``plain``: a TorchRL PPO script (``Collector`` + ``GAE`` + ``ClipPPOLoss``, scalar critic,
  ``make_env("SlopedHopper-12")`` without any FiRL transform);
* ``firl``: ``firl_torchrl.recipes.train`` with ``method=firl`` (FinslerTransform shaping,
  monitoring transforms, the premium critic (V and the event head), RiskPremiumGAE,
  FiRLLoss; pages measured before 2026-12-23 ran the nested learner, now ``FiRLNestedLoss``);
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
``python benchmarks/train_throughput.py [iterations] [rounds]``; ``python
benchmarks/train_throughput.py overlapped [iterations] [rounds]`` times firl, ppo_finsler and
SB3 over the overlapped iterations only and writes docs/bench_train_overlapped.md
(:func:`overlapped`).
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


#: the exact path (what ``auto`` gives short runs and DirectionalTerrain): eager loss,
#: Adam's for-loop step, collect-then-update in this process
EXACT = ["compile=false", "optim.fused=false", "collector.sync=true"]

#: recipe arms: name -> (method, hydra overrides). ``ppo`` and ``firl`` are the default
#: recipes as ``firl train method=<m> task=SlopedHopper-12`` resolves them (its 1M frames
#: are >= 20 iterations, so ``auto`` takes the fast path: compile + fused Adam + collection
#: overlapped with the update in ``collector.num_workers=auto`` worker processes, 1 on two
#: cores); ``+2w``: two collector workers of 4 sims each; ``exact``: :data:`EXACT` (the
#: defaults before the fast path); ``cf-sync``: compile + fused but collect-then-update
#: (what the overlap adds)
RECIPES = {
    "ppo": ("ppo", []),
    "firl": ("firl", []),
    "firl+2w": ("firl", ["collector.num_workers=2"]),
    "firl-exact": ("firl", EXACT),
    "firl-cf-sync": ("firl", ["compile=true", "optim.fused=true", "collector.sync=true"]),
}


def firl_recipe(
    iterations: int,
    num_envs: int = 8,
    method: str = "firl",
    overrides: tuple = (),
    skip: int = 1,
) -> tuple[float, float, str]:
    """``(median frames/s over the iterations after the first ``skip``, the run's wall seconds
    from compose to return, the resolved speed keys)`` of the recipe (``iterations`` measured
    iterations after one warm-up, so ``iterations + 1`` in all)."""
    import statistics

    from firl_torchrl.recipes import compose, train
    from firl_torchrl.recipes.speed import resolve_speed

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        base = [
            f"method={method}",
            "task=SlopedHopper-12",
            f"task.num_envs={num_envs}",
            f"run_dir={d}",
            "progress=false",
            "checkpoint.every=1000",
            *overrides,
        ]
        # the speed keys as the default 1M-frame run resolves them, then a short run
        full = resolve_speed(compose(base))
        speed = [
            f"compile={full.compile}",
            f"optim.fused={full.optim.fused}",
            f"collector.sync={full.collector.sync}",
            f"collector.num_workers={full.collector.num_workers}",
        ]
        res = train(compose([*base, *speed, f"max_iterations={iterations + 1}"]))
    wall = time.perf_counter() - t0
    rows = res.history[skip:]  # the first iteration (or the first ``skip``) is the warm-up
    # the learner's wait for each batch (the whole collection when collect-then-update)
    wait = [r["frames"] - p["frames"] for p, r in zip(res.history[skip - 1 :], rows)]
    wait = [n / r["fps_collect"] for n, r in zip(wait, rows)]
    step = [(r["frames"] - p["frames"]) / r["fps"] for p, r in zip(res.history[skip - 1 :], rows)]
    cpu = [c["learner"] for c in res.cpu[skip:]]
    cpu_c = [c["collect"] for c in res.cpu[skip:]]
    print(
        f"{method} {' '.join(overrides)}: s per iteration {[round(t, 3) for t in step]}, "
        f"of it waiting for the batch {[round(t, 3) for t in wait]}; CPU s of the learner "
        f"{[round(t, 3) for t in cpu]}, of the collection {[round(t, 3) for t in cpu_c]}",
        flush=True,
    )
    return statistics.median(r["fps"] for r in rows), wall, " ".join(speed)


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


def sb3_ppo(iterations: int) -> tuple[float, float, str]:
    """SB3 PPO: ``(median frames/s over the rollout+train iterations after the first, the
    run's wall seconds from construction to return, "")``."""
    import statistics

    from stable_baselines3.common.callbacks import BaseCallback

    starts: list[float] = []

    cpu: list[float] = []

    class Clock(BaseCallback):
        def _on_rollout_start(self) -> None:
            starts.append(time.perf_counter())
            cpu.append(time.process_time())

        def _on_step(self) -> bool:
            return True

    t0 = time.perf_counter()
    model = make_sb3_ppo()
    model.learn(2048 * (iterations + 1), callback=Clock())
    end = time.perf_counter()
    times = [b - a for a, b in zip(starts, [*starts[1:], end])][1:]
    cpu_t = [b - a for a, b in zip(cpu, [*cpu[1:], time.process_time()])][1:]
    print(
        f"sb3: s per iteration {[round(t, 3) for t in times]}; CPU s {[round(t, 3) for t in cpu_t]}"
    )
    return statistics.median(2048 / t for t in times), end - t0, ""


def _measure(name: str, iterations: int) -> tuple[float, float, str, float]:
    """``(frames/s, wall s, speed keys, peak RSS in MiB)`` of one pipeline, in this (fresh
    worker) process (the RSS is this process's: an overlapped arm's workers are not in it)."""
    import resource

    torch.set_num_threads(1)
    if name == "plain":
        t0 = time.perf_counter()
        fps, wall, keys = plain_ppo(iterations), 0.0, ""
        wall = time.perf_counter() - t0
    elif name == "sb3":
        fps, wall, keys = sb3_ppo(iterations)
    else:
        method, overrides = RECIPES[name]
        fps, wall, keys = firl_recipe(iterations, 8, method=method, overrides=tuple(overrides))
    return fps, wall, keys, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main(iterations: int = 3, rounds: int = 3) -> None:
    import importlib.util
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    names = list(RECIPES)
    if importlib.util.find_spec("stable_baselines3") is not None:
        names.append("sb3")
    else:
        print("stable-baselines3 is not installed (pip install firl-torchrl[bench]): no sb3 arm")
    runs: dict[str, list[float]] = {n: [] for n in names}
    walls: dict[str, list[float]] = {n: [] for n in names}
    keys: dict[str, str] = dict.fromkeys(names, "")
    rss: dict[str, float] = {n: 0.0 for n in names}
    loads: list[str] = []
    ctx = mp.get_context("spawn")
    for r in range(rounds):
        order = names if r % 2 == 0 else names[::-1]
        loads.append(_load())
        for name in order:
            with ProcessPoolExecutor(1, mp_context=ctx) as pool:
                fps, wall, speed, peak = pool.submit(_measure, name, iterations).result()
            runs[name].append(fps)
            walls[name].append(wall)
            keys[name] = speed
            rss[name] = max(rss[name], peak)
        print(
            f"round {r + 1}/{rounds} (load {loads[-1]}): "
            + ", ".join(f"{n} {runs[n][-1]:.0f}" for n in names),
            flush=True,
        )
        # the page after every round (a run cut short keeps its finished rounds)
        _write(names, runs, walls, keys, rss, [*loads, _load()], iterations, r + 1)


def _load() -> str:
    import os

    return ", ".join(f"{v:.2f}" for v in os.getloadavg())


def _write(names, runs, walls, keys, rss, loads, iterations, rounds) -> None:
    import statistics

    med = {n: statistics.median(v) for n, v in runs.items()}
    label = {
        "ppo": "ppo recipe, default (scalar critic, GAE, ClipPPOLoss, monitoring transforms)",
        "firl": "firl recipe, default (FinslerTransform + premium critic + FiRLLoss)",
        "firl+2w": "firl recipe, default, collector.num_workers=2 (2 workers x 4 sims)",
        "firl-exact": "firl recipe, exact path (the defaults before: eager, for-loop Adam, sync)",
        "firl-cf-sync": "firl recipe, compile + fused Adam, collect-then-update",
        "sb3": "Stable-Baselines3 PPO (MlpPolicy, firl/SlopedHopper-12-v0, 1 env)",
    }
    rows = [
        f"| {label[n]} | {keys[n] or '-'} | {med[n]:.0f} | "
        f"{statistics.median(walls[n]):.1f} | {rss[n]:.0f} |"
        for n in names
    ]
    ratios = []
    for a in names:
        if a != "sb3" and "sb3" in med:
            per = ", ".join(f"{x / y:.2f}" for x, y in zip(runs[a], runs["sb3"]))
            ratios.append(f"| {a} / sb3 | {med[a] / med['sb3']:.2f} | per round: {per} |")
    text = (
        "# Training throughput: the ppo and firl recipes against SB3 PPO (SlopedHopper-12)\n\n"
        f"`python benchmarks/train_throughput.py {iterations} {rounds}` — collection + updates, "
        "2048 frames per batch (the recipes: 8 batched sims; SB3: one env), 10 epochs "
        "of minibatch 64, lr 3e-4, one torch thread per process, CPU; each measurement in a "
        f"fresh worker process, {rounds} rounds of {iterations + 1} iterations (order "
        "alternating); frames/s: the median over the iterations after the first, then over "
        "the rounds; wall: the whole run (compose to return, with the first iteration, "
        "compile and worker start), median over rounds. Load average (1, 5, 15 min; 2 "
        "shared cores) at the start of each round and at the end: "
        + "; ".join(loads)
        + ".\n\n| pipeline | speed keys (resolved) | frames/s | wall (s) | peak RSS (MiB) |\n"
        "| --- | --- | ---: | ---: | ---: |\n"
        + "\n".join(rows)
        + "\n\n| ratio | median | |\n| --- | ---: | --- |\n"
        + "\n".join(ratios)
        + "\n\nGoal: firl / sb3 >= 2.0 and ppo / sb3 >= 2.0, measured in one run.\n"
    )
    print(text)
    out = Path(__file__).resolve().parent.parent / "docs" / "bench_train_throughput.md"
    out.write_text(text, encoding="utf-8")


#: ``overlapped`` mode: the first iteration whose collection ran beside the previous update
#: with the compile warm-up behind it (iterations 1-21 are skipped: the compile, the worker's
#: start and the first overlapped batch, as in issue 43's figures)
OVERLAP_SKIP = 21

#: ``overlapped`` mode's arms: the default recipes of ppo_finsler and firl, and SB3
OVERLAP_ARMS = ("ppo_finsler", "firl", "sb3")


def _measure_overlapped(name: str, iterations: int) -> tuple[float, float]:
    """``(frames/s, wall s)`` of one arm over the overlapped iterations, in this worker."""
    torch.set_num_threads(1)
    if name == "sb3":
        fps, wall, _ = sb3_ppo(iterations)
        return fps, wall
    fps, wall, _ = firl_recipe(iterations, 8, method=name, skip=OVERLAP_SKIP)
    return fps, wall


def overlapped(iterations: int = 63, rounds: int = 2) -> None:
    """firl against ppo_finsler and SB3 on the default path, over the overlapped iterations.

    Each arm runs ``iterations + 1`` iterations of 2,048 frames in a fresh process; the
    recipes' figure is the median ``fps`` of iterations ``OVERLAP_SKIP + 1`` on, SB3's the
    median of its iterations after the first (SB3 has no warm-up to skip). The arms
    interleave, the order reversed every other round. Writes docs/bench_train_overlapped.md.
    """
    import multiprocessing as mp
    import statistics
    from concurrent.futures import ProcessPoolExecutor

    runs: dict[str, list[float]] = {n: [] for n in OVERLAP_ARMS}
    loads: list[str] = []
    ctx = mp.get_context("spawn")
    for r in range(rounds):
        order = OVERLAP_ARMS if r % 2 == 0 else OVERLAP_ARMS[::-1]
        for name in order:
            loads.append(f"{name} {_load()}")
            with ProcessPoolExecutor(1, mp_context=ctx) as pool:
                fps, _ = pool.submit(_measure_overlapped, name, iterations).result()
            runs[name].append(fps)
            print(f"round {r + 1}/{rounds}: {name} {fps:.0f} frames/s", flush=True)
    loads.append(f"end {_load()}")
    med = {n: statistics.median(v) for n, v in runs.items()}

    def per(a: str, b: str) -> str:
        return ", ".join(f"{x / y:.2f}" for x, y in zip(runs[a], runs[b]))

    rows = [
        f"| {n} | " + " | ".join(f"{v:.0f}" for v in runs[n]) + f" | {med[n]:.0f} |"
        for n in OVERLAP_ARMS
    ]
    text = (
        "# Training throughput over the overlapped iterations: firl, ppo_finsler, SB3\n\n"
        f"`python benchmarks/train_throughput.py overlapped {iterations} {rounds}`: "
        "`SlopedHopper-12`, the default keys as a 1M-frame run resolves them (compile, fused "
        "Adam, collection overlapped with the update), 8 batched sims, 2,048 frames per "
        "batch, 10 epochs of minibatch 64, one torch thread per process; each arm "
        f"{iterations + 1} iterations in a fresh process, the recipes' figure the median "
        f"frames/s of iterations {OVERLAP_SKIP + 1}-{iterations + 1}; SB3 PPO "
        "(`MlpPolicy`, `firl/SlopedHopper-12-v0`, one env, the same batch and epochs) the "
        "median over its iterations after the first. The arms interleave, the order "
        "reversed every other round. Load average (1, 5, 15 min; two shared cores) before "
        "each arm: " + "; ".join(loads) + ".\n\n"
        "| arm | " + " | ".join(f"round {i + 1}" for i in range(rounds)) + " | median |\n"
        "| --- | "
        + " | ".join("---:" for _ in range(rounds))
        + " | ---: |\n"
        + "\n".join(rows)
        + "\n\n| ratio | of the medians | per round |\n| --- | ---: | --- |\n"
        f"| firl / ppo_finsler | {med['firl'] / med['ppo_finsler']:.2f} | "
        f"{per('firl', 'ppo_finsler')} |\n"
        f"| firl / sb3 | {med['firl'] / med['sb3']:.2f} | {per('firl', 'sb3')} |\n"
        f"| ppo_finsler / sb3 | {med['ppo_finsler'] / med['sb3']:.2f} | "
        f"{per('ppo_finsler', 'sb3')} |\n\n"
        "Goals: firl / ppo_finsler >= 0.85, firl / sb3 >= 2.0.\n"
    )
    print(text)
    out = Path(__file__).resolve().parent.parent / "docs" / "bench_train_overlapped.md"
    out.write_text(text, encoding="utf-8")


if __name__ == "__main__":
    if sys.argv[1:2] == ["overlapped"]:
        overlapped(*(int(a) for a in sys.argv[2:4]))
    else:
        main(*(int(a) for a in sys.argv[1:3]))
