"""Where one training iteration's time goes: the ppo and firl recipes against SB3 PPO.

Issue 11 asks for firl and ppo at >= 2x Stable-Baselines3 PPO's frames/s on SlopedHopper-12
with the same hyperparameters (2048 frames per batch, 10 epochs, minibatch 64: 320 minibatch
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

Variants: ``ppo`` with TorchRL's default ``functional=True`` loss (the recipe now sets
``method.loss.functional=false``, bit-equal, tests/test_speed_paths.py), ``optim.fused=true``,
``entropy_bonus=false`` (a diagnostic: the Monte-Carlo entropy of the tanh-normal actor
that PPO computes even at ``entropy_coeff=0``; not adopted, the recipe logs the entropy), and
``compile=true`` (:func:`firl_torchrl.recipes.train.compile_loss`: the loss's forward and
backward as compiled graphs; its compile time is the last column, not counted in the rest).

Writes docs/bench_update_profile.md. ``python benchmarks/update_profile.py [rounds]``.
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
    from firl_torchrl.recipes.train import (
        _checked_total_loss,
        build_modules,
        check_compile,
        compile_loss,
    )

    cfg = compose([f"method={method}", f"task={TASK}", "task.num_envs=8", *overrides])
    fpb, epochs = int(cfg.collector.frames_per_batch), int(cfg.ppo.epochs)
    minibatches = fpb // int(cfg.ppo.mini_batch_size)
    actor, _, loss, advantage = build_modules(cfg, 0)
    optim = graph.make_optimizer(cfg, loss)
    target = graph.make_target_updater(cfg, loss)
    tp = {} if target is None else {"target_params": loss.target_critic_network_params}
    collector = graph.make_collector(cfg, actor, 0, total_frames=fpb * 4)
    rb = graph.make_replay_buffer(cfg)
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
    if compiled is not None:  # compile the forward and the backward graphs, untimed
        rb.empty()
        rb.extend(data.reshape(-1))
        t0 = time.perf_counter()
        compiled(rb.sample())[1].backward()
        optim.zero_grad(set_to_none=True)
        out_t["compile_s"] = time.perf_counter() - t0
    per_round: dict[str, list[float]] = {k: [] for k in PHASES}
    clip = float(cfg.optim.max_grad_norm)
    params = list(loss.parameters())
    for _ in range(rounds):
        acc = dict.fromkeys(PHASES, 0.0)
        for _ in range(epochs):
            rb.empty()
            rb.extend(data.reshape(-1))
            for _ in range(minibatches):
                t = [time.perf_counter()]
                batch = rb.sample()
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


def _ms(x: float | None) -> str:
    return "" if x is None else f"{1e3 * x:.0f}"


def main(rounds: int = 3) -> None:
    torch.set_num_threads(1)
    load0 = os.getloadavg()[0]
    arms = {
        "ppo (recipe: functional=false)": ("ppo", []),
        "ppo, functional=true (TorchRL default)": ("ppo", ["method.loss.functional=true"]),
        "ppo + optim.fused": ("ppo", ["optim.fused=true"]),
        "ppo, entropy_bonus=false (diagnostic)": ("ppo", ["method.loss.entropy_bonus=false"]),
        "ppo + compile": ("ppo", ["compile=true"]),
        "ppo + compile + optim.fused": ("ppo", ["compile=true", "optim.fused=true"]),
        "firl (recipe)": ("firl", []),
        "firl + optim.fused": ("firl", ["optim.fused=true"]),
        "firl + compile": ("firl", ["compile=true"]),
        "firl + compile + optim.fused": ("firl", ["compile=true", "optim.fused=true"]),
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
    load1 = os.getloadavg()[0]

    cols = ["collect", "physics", "advantage", *PHASES, "update", "total"]
    lines = [
        "# Update profile: where one 2048-frame iteration goes (issue 11)",
        "",
        f"`python benchmarks/update_profile.py {rounds}`, {time.strftime('%Y-%m-%d')}, "
        f"{TASK}, 8 envs, one torch thread, 10 epochs x 32 minibatches of 64; load average "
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
    if sb3 is not None:
        budget = sb3["total"] / 2
        lines += [
            "",
            f"**The goal's budget.** 2x SB3 means {1e3 * budget:.0f} ms per iteration, "
            f"{2048 / budget:.0f} frames/s. The recipe's collection alone takes "
            f"{_ms(rows['ppo (recipe: functional=false)']['collect'])} ms of it, and its "
            f"update {1e3 * rows['ppo (recipe: functional=false)']['update'] / 320:.2f} ms "
            f"per minibatch against SB3's {1e3 * sb3['update'] / 320:.2f} ms.",
        ]
    text = "\n".join(lines) + "\n"
    print(text)
    out = Path(__file__).resolve().parents[1] / "docs" / "bench_update_profile.md"
    out.write_text(text)
    print(f"written: {out}")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
