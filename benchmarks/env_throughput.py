"""Env-step throughput of every MuJoCo task against its physical floor.

For each task it measures env-steps per second (one env-step = ``frame_skip`` physics steps
of one simulation) with uniformly random actions:

* ``mj_step floor``: raw ``mujoco.mj_step(model, data, nstep=frame_skip)`` on the task's own
  compiled model, nothing else (the physical floor);
* ``gymnasium step``: gymnasium's own ``env.step`` (sloped gym tasks, ``xml_file=``);
* ``torchrl GymEnv``: bare torchrl ``GymEnv`` around it;
* ``make_env(backend="gymnasium")``: GymEnv + MujocoKinematics, DoubleToFloat, StepCounter,
  TaskProgress (what a recipe gets without batching);
* ``batched env, N sims``: ``SlopedGymBatchEnv`` / ``SpotTerrainEnv`` alone;
* ``make_env(num_envs=N)``: the same with all the transforms (the library default).

TorchRL envs are stepped the way a collector steps them (``step_and_maybe_reset``).
Writes ``docs/bench_env_throughput.md``.

Usage::

    python benchmarks/env_throughput.py [--seconds 2] [--tasks SlopedHopper-12 ...]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import mujoco
import numpy as np
import torch

from firl_torchrl.envs import list_tasks, make_env
from firl_torchrl.transforms import mujoco_handles


def _rate(step_fn, batch: int, seconds: float) -> float:
    step_fn()  # warm-up
    n, t0 = 0, time.perf_counter()
    while True:
        step_fn()
        n += 1
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return n * batch / dt


def floor_rate(model: mujoco.MjModel, frame_skip: int, seconds: float) -> float:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    ctrls = rng.uniform(lo, hi, (256, model.nu))
    state = {"i": 0}
    qpos0 = data.qpos.copy()

    def step():
        data.ctrl[:] = ctrls[state["i"] % 256]
        state["i"] += 1
        mujoco.mj_step(model, data, nstep=frame_skip)
        if state["i"] % 200 == 0:  # keep the state near the start pose, as resets would
            mujoco.mj_resetData(model, data)
            data.qpos[:] = qpos0
            mujoco.mj_forward(model, data)

    return _rate(step, 1, seconds)


def torchrl_rate(env, seconds: float) -> float:
    batch = max(1, int(np.prod(env.batch_size)))
    td = env.reset()
    actions = [env.action_spec.rand() for _ in range(64)]
    state = {"i": 0, "td": td}

    def step():
        td = state["td"]
        td["action"] = actions[state["i"] % 64]
        state["i"] += 1
        _, state["td"] = env.step_and_maybe_reset(td)

    return _rate(step, batch, seconds)


def gym_rate(gym_id: str, xml: str, seconds: float) -> float:
    import gymnasium as gym

    env = gym.make(gym_id, xml_file=xml)
    env.reset(seed=0)
    acts = [env.action_space.sample() for _ in range(64)]
    state = {"i": 0}

    def step():
        _, _, term, trunc, _ = env.step(acts[state["i"] % 64])
        state["i"] += 1
        if term or trunc:
            env.reset()

    return _rate(step, 1, seconds)


def frame_skip_of(env) -> int:
    base = env.base_env
    if hasattr(base, "rules"):
        return base.rules.frame_skip
    if hasattr(base, "n_substeps"):  # SpotTerrainEnv
        return base.n_substeps
    inner = getattr(base, "_env", None)
    if inner is not None and hasattr(inner, "unwrapped") and hasattr(inner.unwrapped, "frame_skip"):
        return inner.unwrapped.frame_skip
    if inner is not None and hasattr(inner, "_n_sub_steps"):
        return inner._n_sub_steps
    return 1


def bench_task(task: str, seconds: float, sizes: list[int]) -> list[tuple[str, float]]:
    rows: list[tuple[str, float]] = []
    probe = make_env(task, seed=0)
    model = mujoco_handles(probe.base_env)[0][0]
    fs = frame_skip_of(probe)
    rows.append((f"mj_step floor (frame_skip={fs})", floor_rate(model, fs, seconds)))
    probe.close()
    if task.startswith("Sloped"):
        from torchrl.envs import GymEnv

        from firl_torchrl.envs.sloped import SLOPED_ROBOTS, sloped_xml

        # Sloped<Robot>-<deg>, or its stress variant Sloped<Robot>-<deg>-wind (the same physics)
        robot = task.split("-")[0].removeprefix("Sloped")
        angle = float(task.split("-", 1)[1].removesuffix("-wind"))
        xml, gym_id = sloped_xml(robot, angle), SLOPED_ROBOTS[robot]["gym_id"]
        rows.append(("gymnasium step", gym_rate(gym_id, xml, seconds)))
        rows.append(("torchrl GymEnv", torchrl_rate(GymEnv(gym_id, xml_file=xml), seconds)))
        env = make_env(task, seed=0, backend="gymnasium")
        rows.append(('make_env(backend="gymnasium")', torchrl_rate(env, seconds)))
        from firl_torchrl.envs.batched import SlopedGymBatchEnv

        for n in sizes:
            bare = SlopedGymBatchEnv(robot, angle, num_envs=n, seed=0)
            rows.append((f"batched env alone, {n} sims", torchrl_rate(bare, seconds)))
            rows.append(
                (
                    f"make_env(num_envs={n})",
                    torchrl_rate(make_env(task, num_envs=n, seed=0), seconds),
                )
            )
    elif task.startswith("dmc/"):
        rows.append(
            ("make_env (DMControlEnv + transforms)", torchrl_rate(make_env(task, seed=0), seconds))
        )
    elif task.startswith("Spot"):
        for n in sizes[:2]:
            env = make_env(task, num_envs=n, seed=0)
            rows.append((f"make_env(num_envs={n})", torchrl_rate(env, seconds)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--tasks", nargs="*", default=None)
    parser.add_argument("--num-envs", type=int, nargs="*", default=[1, 16, 64])
    parser.add_argument(
        "--out",
        default=str(Path(__file__).resolve().parents[1] / "docs" / "bench_env_throughput.md"),
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    tasks = args.tasks or [t for t in list_tasks() if not t.startswith("DirectionalTerrain")]
    lines = [
        "# Env throughput (env-steps/s)",
        "",
        "Written by `benchmarks/env_throughput.py` "
        f"(`--seconds {args.seconds}`); {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, torch threads 1, load average at start "
        f"{os.getloadavg()[0]:.2f} (the machine is shared: compare rows of one run, not runs).",
        "One env-step = `frame_skip` physics steps of one simulation; random actions; TorchRL",
        "envs stepped with `step_and_maybe_reset` like a collector. `% floor` = rate / the raw",
        "`mj_step` rate of the same model measured in the same run.",
        "",
    ]
    for task in tasks:
        rows = bench_task(task, args.seconds, args.num_envs)
        floor = rows[0][1]
        lines += [f"## {task}", "", "| pipeline | env-steps/s | % floor |", "|---|---:|---:|"]
        for name, rate in rows:
            lines.append(f"| {name} | {rate:,.0f} | {100 * rate / floor:.0f}% |")
            print(
                f"{task:24s} {name:42s} {rate:10,.0f} steps/s  ({100 * rate / floor:5.1f}% of floor)"
            )
        lines.append("")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
