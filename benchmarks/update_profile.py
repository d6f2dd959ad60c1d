"""Where one training iteration's time goes: the ppo and firl recipes against SB3 PPO.

The goal: firl and ppo at >= 2x Stable-Baselines3 PPO's frames/s on SlopedHopper-12 with
the same hyperparameters (2048 frames per batch, 10 epochs, minibatch 64: 320 minibatch
updates per iteration). This script splits one iteration into its phases, in one process,
one torch thread:

* **collect**: one 2048-frame batch from the recipe's collector (8 envs), after a warm-up
  batch; **physics** is the part of it spent in ``mujoco.mj_step`` (what threaded
  ``mujoco.rollout`` could spread over the cores; the rest is the collector, the env's
  Python, the transforms and the policy);
* **advantage**: the recipe's value estimator on the batch (once per epoch in the recipe);
* per minibatch: **sample** (TorchRL's replay buffer, ``SamplerWithoutReplacement``),
  **forward** (the loss module), **check** (the recipe's non-finite check and sum),
  **backward**, **clip** (``clip_grad_norm_``), **step** (Adam + ``zero_grad``), **target**
  (the target critic's ``SoftUpdate``, firl only), **log** (the scalars the recipe logs).

Each phase is the median over ``rounds`` passes of ``10 x 32`` minibatches. SB3's iteration
is split the same way (``collect_rollouts`` against ``train()``) on the gymnasium id
``firl/SlopedHopper-12-v0`` (SB3 comes from the ``bench`` extra; the SB3 rows are left out
when it is missing).

Arms: the exact path (eager loss, Adam's for-loop step) and the fast path's update
(``compile=true``, :func:`firl_torchrl.recipes.speed.compile_loss`, + ``optim.fused=true``;
the compile time is the last column, not counted in the rest) for ppo and firl, each
collect-then-update so that the phases are timed apart. Then the default recipes as ``firl
train`` resolves them for a long run (collection overlapped with the update,
``collector.sync=false``): the iteration and the learner's wait for its batch; and the
physical floor: ``mj_step`` alone for 2048 frames, plus the compiled loss's forward and
backward.

Writes docs/bench_update_profile.md. ``python benchmarks/update_profile.py [rounds]``;
``python benchmarks/update_profile.py floor`` prints the floor in CPU seconds only.
"""

from __future__ import annotations

import contextlib
import os
import statistics
import sys
import time
from pathlib import Path

import torch

PHASES = ("sample", "forward", "check", "backward", "clip", "step", "target", "log")
TASK = "SlopedHopper-12"


@contextlib.contextmanager
def _timed_mj_step():
    """Sum the seconds spent in ``mujoco.mj_step`` (the batched MuJoCo env's physics) inside
    the block into the yielded one-element list; the wrapper adds well under 1 us a call."""
    import mujoco

    spent, step = [0.0], mujoco.mj_step

    def timed(*args, **kwargs):
        t = time.perf_counter()
        step(*args, **kwargs)
        spent[0] += time.perf_counter() - t

    mujoco.mj_step = timed
    try:
        yield spent
    finally:
        mujoco.mj_step = step


def recipe_profile(method: str, overrides: list[str], rounds: int) -> dict[str, float]:
    """Seconds per 2048-frame iteration of each phase of the ``method`` recipe."""
    from firl_torchrl.recipes import compose, graph
    from firl_torchrl.recipes.speed import check_compile, compile_loss, resolve_speed
    from firl_torchrl.recipes.train import _checked_total_loss, build_modules, epoch_minibatches

    # collect-then-update, so that the collection is timed on its own (the overlap: below)
    cfg = compose(
        [f"method={method}", f"task={TASK}", "task.num_envs=8", *overrides, "collector.sync=true"]
    )
    cfg = resolve_speed(cfg, n_iters=1)
    fpb, epochs = int(cfg.collector.frames_per_batch), int(cfg.ppo.epochs)
    minibatches = fpb // int(cfg.ppo.mini_batch_size)
    actor, _, loss, advantage = build_modules(cfg, 0)
    optim = graph.make_optimizer(cfg, loss)
    target = graph.make_target_updater(cfg, loss)
    if hasattr(loss, "target_estimator_kwargs"):  # firl: its plain target module
        tp = loss.target_estimator_kwargs()
    else:
        tp = {} if target is None else {"target_params": loss.target_critic_network_params}
    collector = graph.make_collector(cfg, actor, 0, total_frames=fpb * 4)
    compiled = compile_loss(loss) if check_compile(cfg) else None
    stream = iter(collector)
    next(stream)  # warm-up
    with _timed_mj_step() as physics:
        t0 = time.perf_counter()
        data = next(stream)
        out_t = {"collect": time.perf_counter() - t0}
    out_t["physics"] = physics[0]
    t0 = time.perf_counter()
    with torch.no_grad():
        advantage(data, **tp)
    out_t["advantage"] = epochs * (time.perf_counter() - t0)
    mbs = int(cfg.ppo.mini_batch_size)
    if compiled is not None:  # compile the forward and the backward graphs, untimed
        t0 = time.perf_counter()
        compiled(next(epoch_minibatches(data, mbs)))[1].backward()
        optim.zero_grad(set_to_none=True)
        out_t["compile_s"] = time.perf_counter() - t0
    per_round: dict[str, list[float]] = {k: [] for k in PHASES}
    clip = float(cfg.optim.max_grad_norm)
    params = list(loss.parameters())
    for _ in range(rounds):
        acc = dict.fromkeys(PHASES, 0.0)
        for _ in range(epochs):
            batches = epoch_minibatches(data, mbs)
            for _ in range(minibatches):
                t = [time.perf_counter()]
                batch = next(batches)
                t.append(time.perf_counter())
                if compiled is None:
                    out = loss(batch)
                    t.append(time.perf_counter())
                    total = _checked_total_loss(out, 1)
                else:
                    out, total = compiled(batch)
                    t.append(time.perf_counter())
                    total = _checked_total_loss(out, 1, total)
                t.append(time.perf_counter())
                total.backward()
                t.append(time.perf_counter())
                torch.nn.utils.clip_grad_norm_(params, clip)
                t.append(time.perf_counter())
                optim.step()
                optim.zero_grad(set_to_none=True)
                t.append(time.perf_counter())
                if target is not None:
                    target.step()
                t.append(time.perf_counter())
                keys = [k for k, v in out.items() if v.numel() == 1]
                torch.cat([out[k].detach().reshape(1) for k in keys]).tolist()
                t.append(time.perf_counter())
                for k, a, b in zip(PHASES, t, t[1:]):
                    acc[k] += b - a
        for k in PHASES:
            per_round[k].append(acc[k])
    collector.shutdown()
    out_t.update({k: statistics.median(v) for k, v in per_round.items()})
    out_t["update"] = sum(out_t[k] for k in PHASES)
    out_t["total"] = out_t["collect"] + out_t["advantage"] + out_t["update"]
    out_t["minibatches"] = epochs * minibatches
    return out_t


def sb3_profile(rounds: int) -> dict[str, float] | None:
    """SB3 PPO's collect and update seconds per 2048-frame iteration (median of rounds)."""
    import importlib.util

    if importlib.util.find_spec("stable_baselines3") is None:
        return None  # pip install firl-torchrl[bench]
    from train_throughput import make_sb3_ppo  # this folder's script: the same SB3 arm

    model = make_sb3_ppo()
    model.learn(2048)  # warm-up; leaves a full rollout buffer
    updates, totals = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        model.learn(2048, reset_num_timesteps=False)
        totals.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        model.train()  # the same 320 minibatch updates on the buffer just collected
        updates.append(time.perf_counter() - t0)
    total, update = statistics.median(totals), statistics.median(updates)
    return {
        "collect": total - update,
        "update": update,
        "total": total,
        "minibatches": 320,
    }


def overlap_profile(method: str, iterations: int) -> dict[str, float]:
    """The default recipe as ``firl train`` resolves it for a long run (compile, fused Adam,
    collection overlapped with the update): seconds per iteration, and of it the learner's
    wait for the batch, medians over the iterations after the first."""
    import tempfile

    from firl_torchrl.recipes import compose, train
    from firl_torchrl.recipes.speed import resolve_speed

    with tempfile.TemporaryDirectory() as d:
        base = [f"method={method}", f"task={TASK}", f"run_dir={d}", "progress=false"]
        full = resolve_speed(compose(base))
        speed = [
            f"compile={full.compile}",
            f"optim.fused={full.optim.fused}",
            f"collector.sync={full.collector.sync}",
            f"collector.num_workers={full.collector.num_workers}",
        ]
        res = train(compose([*base, *speed, f"max_iterations={iterations + 1}"]))
    rows = res.history[1:]
    return {
        "iteration": statistics.median(2048 / r["fps"] for r in rows),
        "wait": statistics.median(2048 / r["fps_collect"] for r in rows),
        "keys": " ".join(speed),
    }


def physics_floor(rounds: int) -> float:
    """Seconds of ``mj_step`` alone for 2048 frames of the recipe's sims (8 SlopedHopper-12
    ``MjData``, 256 env steps each of ``frame_skip`` substeps, zero controls), median."""
    import mujoco

    from firl_torchrl.envs.batched import SlopedGymBatchEnv

    env = SlopedGymBatchEnv("Hopper", 12.0, num_envs=8, seed=0)
    env.reset()
    fs, times = env.rules.frame_skip, []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(256):
            for d in env.datas:
                mujoco.mj_step(env.model, d, nstep=fs)
        times.append(time.perf_counter() - t0)
        env.reset()
    return statistics.median(times)


def cpu_floor(rounds: int = 3) -> None:
    """``python benchmarks/update_profile.py floor``: the physical floor in CPU seconds
    (``time.process_time``, so that other jobs' load counts less than in wall time): ``mj_step``
    alone for 2048 frames (:func:`physics_floor`'s loop) and the compiled loss's forward +
    backward for 10 x 32 minibatches of 64, ppo and firl; prints frames/s on one core
    (``2048 / (physics + forward + backward)``) and on two (``2048 / max(...)``)."""
    import mujoco

    from firl_torchrl.envs.batched import SlopedGymBatchEnv
    from firl_torchrl.recipes import compose, graph
    from firl_torchrl.recipes.speed import compile_loss, resolve_speed
    from firl_torchrl.recipes.train import build_modules, epoch_minibatches

    env = SlopedGymBatchEnv("Hopper", 12.0, num_envs=8, seed=0)
    env.reset()
    fs, times = env.rules.frame_skip, []
    for _ in range(rounds):
        t0 = time.process_time()
        for _ in range(256):
            for d in env.datas:
                mujoco.mj_step(env.model, d, nstep=fs)
        times.append(time.process_time() - t0)
        env.reset()
    physics = statistics.median(times)
    print(f"mj_step, 2048 frames: {1e3 * physics:.0f} ms CPU", flush=True)
    for method in ("ppo", "firl"):
        over = [f"method={method}", f"task={TASK}", "collector.sync=true"]
        cfg = resolve_speed(compose([*over, "compile=true", "optim.fused=true"]), n_iters=1)
        actor, _, loss, adv = build_modules(cfg, 0)
        collector = graph.make_collector(cfg, actor, 0)
        data = next(iter(collector))
        collector.shutdown()
        if hasattr(loss, "target_estimator_kwargs"):  # firl: its plain target module
            tp = loss.target_estimator_kwargs()
        else:
            tp = {"target_params": loss.target_critic_network_params}
        with torch.no_grad():
            adv(data, **(tp if getattr(loss, "delay_value", False) else {}))
        fn = compile_loss(loss)
        fn(next(epoch_minibatches(data, 64)))[1].backward()  # compile, untimed
        spent = []
        for _ in range(rounds):
            acc = 0.0
            for _ in range(10):
                for batch in epoch_minibatches(data, 64):
                    t0 = time.process_time()
                    fn(batch)[1].backward()
                    acc += time.process_time() - t0
                    loss.zero_grad(set_to_none=True)
            spent.append(acc)
        fb = statistics.median(spent)
        print(
            f"{method}: forward+backward x320: {1e3 * fb:.0f} ms CPU; floor one core "
            f"{2048 / (physics + fb):.0f} frames/s; two cores {2048 / max(physics, fb):.0f} "
            "frames/s",
            flush=True,
        )


def _ms(x: float | None) -> str:
    return "" if x is None else f"{1e3 * x:.0f}"


def main(rounds: int = 3) -> None:
    torch.set_num_threads(1)
    load0 = os.getloadavg()[0]
    eager = ["compile=false", "optim.fused=false"]
    fast = ["compile=true", "optim.fused=true"]
    arms = {
        "ppo, eager, for-loop Adam (the exact path)": ("ppo", eager),
        "ppo, compile + fused Adam (the fast path's update)": ("ppo", fast),
        "firl, eager, for-loop Adam (the exact path)": ("firl", eager),
        "firl, compile + fused Adam (the fast path's update)": ("firl", fast),
    }
    rows = {}
    for name, (method, overrides) in arms.items():
        rows[name] = recipe_profile(method, overrides, rounds)
        r = rows[name]
        print(f"{name}: {r['total']:.2f} s/iteration ({2048 / r['total']:.0f} frames/s)")
    sb3 = sb3_profile(rounds)
    if sb3 is not None:
        rows["SB3 PPO"] = sb3
        print(f"SB3 PPO: {sb3['total']:.2f} s/iteration ({2048 / sb3['total']:.0f} frames/s)")
    overlap = {m: overlap_profile(m, rounds) for m in ("ppo", "firl")}
    for m, o in overlap.items():
        print(f"{m} default (overlapped): {o}")
    physics = physics_floor(rounds)
    load1 = os.getloadavg()[0]

    cols = ["collect", "physics", "advantage", *PHASES, "update", "total"]
    lines = [
        "# Update profile: where one 2048-frame iteration goes",
        "",
        f"`python benchmarks/update_profile.py {rounds}`, {time.strftime('%Y-%m-%d')}, "
        f"{TASK}, 8 envs, one torch thread, 10 epochs x 32 minibatches of 64 (drawn by "
        "`train.epoch_minibatches`, as the loop does); collect-then-update, so that each "
        "phase is timed on its own; load average "
        f"{load0:.2f} at the start, {load1:.2f} at the end. Milliseconds per iteration "
        f"(per-minibatch phases summed over the 320 minibatches, median of {rounds} passes); "
        "frames/s = 2048 / total.",
        "",
        "| arm | " + " | ".join(cols) + " | frames/s | ms per minibatch | compile (s) |",
        "|---|" + "---:|" * (len(cols) + 3),
    ]
    for name, r in rows.items():
        cells = [_ms(r.get(c)) for c in cols]
        per_mb = 1e3 * r["update"] / r["minibatches"]
        lines.append(
            f"| {name} | "
            + " | ".join(cells)
            + f" | {2048 / r['total']:.0f} | {per_mb:.2f} | "
            + (f"{r['compile_s']:.0f} |" if "compile_s" in r else " |")
        )
    lines += [
        "",
        "**The default recipes, overlapped** (`firl train method=<m> task=SlopedHopper-12` as "
        "it resolves for its 1M frames, run for "
        f"{rounds + 1} iterations; medians over the iterations after the first): ms per "
        "iteration, and of it the learner's wait for the batch (the collection the update "
        "did not hide).",
        "",
        "| recipe | speed keys | iteration | wait | frames/s |",
        "|---|---|---:|---:|---:|",
    ]
    for m, o in overlap.items():
        lines.append(
            f"| {m} | {o['keys']} | {_ms(o['iteration'])} | {_ms(o['wait'])} | "
            f"{2048 / o['iteration']:.0f} |"
        )
    lines += [
        "",
        "**The physical floor** of this machine: `mj_step` alone for 2048 frames (8 sims x 256 "
        f"steps x frame_skip 4, zero controls): {_ms(physics)} ms. With the compiled loss's "
        "forward + backward of the fast-path rows above (320 minibatches):",
        "",
        "| recipe | mj_step + forward + backward (ms) | frames/s, one core | "
        "frames/s, two cores (max of physics, forward + backward) |",
        "|---|---:|---:|---:|",
    ]
    for m in ("ppo", "firl"):
        r = rows[f"{m}, compile + fused Adam (the fast path's update)"]
        fb = r["forward"] + r["backward"]
        lines.append(
            f"| {m} | {_ms(physics + fb)} | {2048 / (physics + fb):.0f} | "
            f"{2048 / max(physics, fb):.0f} |"
        )
    if sb3 is not None:
        budget = sb3["total"] / 2
        lines += [
            "",
            f"**The goal's budget.** 2x SB3 means {1e3 * budget:.0f} ms per iteration, "
            f"{2048 / budget:.0f} frames/s.",
        ]
    text = "\n".join(lines) + "\n"
    print(text)
    out = Path(__file__).resolve().parents[1] / "docs" / "bench_update_profile.md"
    out.write_text(text)
    print(f"written: {out}")


if __name__ == "__main__":
    if sys.argv[1:2] == ["floor"]:
        torch.set_num_threads(1)
        cpu_floor()
    else:
        main(*(int(a) for a in sys.argv[1:2]))
