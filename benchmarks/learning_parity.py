"""Learning parity: the project's ``ppo`` recipe against Stable-Baselines3 PPO on Hopper-v5.

Three arms, the same hyperparameters (the TorchRL / SB3 MuJoCo PPO defaults: 2048 frames per
batch, 10 epochs of minibatch 64, lr 3e-4, gamma 0.99, GAE lambda 0.95, clip 0.2, no entropy
bonus), the same env reward (gymnasium Hopper-v5's own, undiscounted), one torch thread:

* ``ours``: ``firl_torchrl.recipes.train`` with ``method=ppo task=SlopedHopper-12
  task.id=SlopedHopper-0`` (the recipe's Hopper task node on a 0-degree floor, i.e. the flat
  stock scene; 8 batched sims of 256 steps per batch, the recipe's default). The training
  graph is the recipe's; the collector is wrapped by a recorder that only reads each batch's
  ``("next", "reward")`` / ``("next", "done")`` and sums the rewards of every finished
  episode (the recipe logs no episode return for ``ppo``). Partial episodes cut by the
  recipe's segment resets (``collector.reset()`` every ``checkpoint.every`` iterations) are
  dropped. ``collector.sync=true``: collect, then update (on-policy).
* ``ours_lag``: the same with ``collector.sync=false`` (what ``collector.sync=auto`` resolves
  to on a MuJoCo run of at least 20 iterations): the next batch is collected in a worker
  process while the learner updates, a policy lag of one update.
* ``sb3``: ``stable_baselines3.PPO("MlpPolicy")`` on ``gymnasium.make("Hopper-v5")`` (one env,
  ``make_vec_env`` adds ``Monitor``; the returns are Monitor's, read by a callback).

Before training, :func:`check_stock_hopper` checks that ``SlopedHopper-0`` is gymnasium's
Hopper-v5: the compiled model arrays, the reset rule, and observation / reward / termination
along random-action episodes started from the same gymnasium reset states.

The runs go to a pool of ``--workers`` spawned worker processes (1 by default: the
``ours_lag`` arm uses both cores of this project's machine). Each finished run is written to
``--raw-dir`` (``benchmarks/results/learning_parity/<arm>_seed<s>_<frames>.json``: its
episodes, wall time and load average) and a rerun skips the runs found there, so a killed
invocation resumes run by run; the page is drawn from every requested run found there (all
runs also go to ``--raw``; ``--from-raw`` redraws from that file). Writes
docs/img/learning_parity.png and docs/bench_learning_parity.md.

``python benchmarks/learning_parity.py --frames 300000 --seeds 0 1 2``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
FPB = 2048
TASK = "SlopedHopper-0"
HPARAMS = dict(
    n_steps=FPB, batch_size=64, n_epochs=10, learning_rate=3e-4, gamma=0.99, gae_lambda=0.95
)
ARMS = {
    "ours": "firl_torchrl ppo recipe, collector.sync=true (SlopedHopper-0, 8 batched sims)",
    "ours_lag": "firl_torchrl ppo recipe, collector.sync=false (overlapped, one-update lag)",
    "sb3": "Stable-Baselines3 PPO (MlpPolicy, gymnasium Hopper-v5, 1 env)",
}
#: the recipe overrides of each of our arms: ``ours`` collects then updates (on-policy),
#: ``ours_lag`` overlaps collection with the update (collector.sync=false, what
#: collector.sync=auto resolves to on a MuJoCo run of at least AUTO_MIN_ITERATIONS iterations)
ARM_OVERRIDES = {"ours": ["collector.sync=true"], "ours_lag": ["collector.sync=false"]}
COLORS = {"ours": "tab:blue", "ours_lag": "tab:green", "sb3": "tab:orange"}


# --------------------------------------------------------------------------- env check
def check_stock_hopper(episodes: int = 10, max_steps: int = 1000, seed: int = 0) -> dict[str, Any]:
    """Compare ``SlopedHopper-0`` (the batched backend the recipe uses) with ``Hopper-v5``.

    Returns the largest differences found: model arrays, the reset rule's initial state and
    noise scale, and per step of ``episodes`` random-action episodes (each from the same
    gymnasium reset state) the observation, the reward and the termination flag.
    """
    import gymnasium as gym
    import mujoco
    from tensordict import TensorDict

    from firl_torchrl.envs.batched import SlopedGymBatchEnv
    from firl_torchrl.envs.registry import make_env

    stock = gym.make("Hopper-v5")
    ours = SlopedGymBatchEnv("Hopper", 0.0, num_envs=1)
    su = stock.unwrapped
    out: dict[str, Any] = {}
    fields = [
        "body_pos", "body_quat", "body_mass", "body_inertia", "geom_pos", "geom_quat",
        "geom_size", "geom_friction", "jnt_axis", "jnt_pos", "jnt_range", "qpos0",
        "actuator_gear", "actuator_ctrlrange", "dof_damping", "dof_armature",
    ]  # fmt: skip
    sm, om = su.model, ours.model
    out["model_max_abs_diff"] = max(
        float(np.abs(getattr(sm, f) - getattr(om, f)).max()) for f in fields
    )
    out["timestep_equal"] = sm.opt.timestep == om.opt.timestep
    out["frame_skip_equal"] = su.frame_skip == ours.rules.frame_skip
    out["init_state_max_abs_diff"] = float(
        max(
            np.abs(su.init_qpos - ours.init_qpos).max(), np.abs(su.init_qvel - ours.init_qvel).max()
        )
    )
    out["reset_noise_equal"] = su._reset_noise_scale == ours.rules.reset_noise_scale
    rng = np.random.default_rng(seed)
    d_obs = d_rew = 0.0
    term_mismatch = steps = 0
    for ep in range(episodes):
        stock.reset(seed=seed + ep)
        ours.reset()
        ours.set_state(0, su.data.qpos.copy(), su.data.qvel.copy())
        for _ in range(max_steps):
            a = rng.uniform(-1, 1, size=3).astype(np.float32)
            obs, rew, term, trunc, _ = stock.step(a)
            td = ours.step(TensorDict({"action": torch.from_numpy(a)[None]}, [1]))["next"]
            d_obs = max(d_obs, float(np.abs(td["observation"][0].double().numpy() - obs).max()))
            d_rew = max(d_rew, abs(float(td["reward"][0, 0]) - rew))
            term_mismatch += int(bool(td["terminated"][0, 0]) != term)
            steps += 1
            if term or trunc:
                break
    out.update(obs_max_abs_diff=d_obs, reward_max_abs_diff=d_rew)
    out.update(termination_mismatches=term_mismatch, steps=steps)
    # the finished task: truncation at gymnasium's TimeLimit, float32 observations
    env = make_env(TASK, num_envs=1, seed=0)
    out["max_episode_steps"] = int(stock.spec.max_episode_steps)
    out["task_obs_dtype"] = str(env.observation_spec["observation"].dtype)
    env.close()
    stock.close()
    del mujoco
    return out


# --------------------------------------------------------------------------- arms
class _RecordingCollector:
    """Wraps the recipe's collector; sums the reward of each finished episode per env.

    Reads ``("next", "reward")`` and ``("next", "done")`` of every batch and changes nothing;
    ``reset()`` (the recipe's segment boundary) drops the partial episodes.
    """

    def __init__(self, inner: Any, sink: list) -> None:
        self._inner, self._sink = inner, sink
        self._ret = self._len = None
        self._frames = 0
        self._reset_next = False

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def reset(self, *args: Any, **kwargs: Any) -> Any:
        self._ret = self._len = None
        return self._inner.reset(*args, **kwargs)

    def __iter__(self):
        for data in self._inner:
            self._record(data)
            yield data

    # the overlapped collector (collector.sync=false): a request with a seed re-seeds and
    # resets the envs before its batch, so the partial episodes end with the batch before
    def send(self, index: int, weights: Any, seed: int | None = None) -> None:
        self._reset_next = self._reset_next or seed is not None
        self._inner.send(index, weights, seed)

    def receive(self) -> Any:
        data = self._inner.receive()
        if self._reset_next:
            self._ret = self._len = None
            self._reset_next = False
        self._record(data)
        return data

    def _record(self, data: Any) -> None:
        reward = data["next", "reward"].reshape(*data.batch_size).double()
        done = data["next", "done"].reshape(*data.batch_size)
        n_env = int(np.prod(data.batch_size[:-1]))
        reward, done = reward.reshape(n_env, -1), done.reshape(n_env, -1)
        if self._ret is None:
            self._ret = torch.zeros(n_env, dtype=torch.float64)
            self._len = torch.zeros(n_env, dtype=torch.long)
        for t in range(reward.shape[1]):
            self._ret += reward[:, t]
            self._len += 1
            ended = done[:, t]
            if ended.any():
                frame = self._frames + (t + 1) * n_env
                for i in ended.nonzero().flatten().tolist():
                    self._sink.append((frame, float(self._ret[i]), int(self._len[i])))
                self._ret[ended] = 0.0
                self._len[ended] = 0
        self._frames += data.numel()


def run_ours(frames: int, seed: int, overrides: tuple[str, ...] = ()) -> dict[str, Any]:
    from firl_torchrl.recipes import compose, graph, train

    episodes: list = []
    make = graph.make_collector

    def recording(*args: Any, **kwargs: Any) -> Any:
        return _RecordingCollector(make(*args, **kwargs), episodes)

    graph.make_collector = recording
    try:
        with tempfile.TemporaryDirectory() as d:
            cfg = compose(
                [
                    "method=ppo",
                    "task=SlopedHopper-12",
                    f"task.id={TASK}",
                    f"collector.frames_per_batch={FPB}",
                    f"collector.total_frames={frames}",
                    f"seed={seed}",
                    f"run_dir={d}",
                    "progress=false",
                    *overrides,
                ]
            )
            assert cfg.method.finsler is None and cfg.ppo.epochs == 10
            res = train(cfg)
    finally:
        graph.make_collector = make
    return {"episodes": episodes, "frames": res.frames}


def run_sb3(frames: int, seed: int) -> dict[str, Any]:
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    episodes: list = []

    class Record(BaseCallback):
        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    ep = info["episode"]
                    episodes.append((self.num_timesteps, float(ep["r"]), int(ep["l"])))
            return True

    env = make_vec_env("Hopper-v5", n_envs=1, seed=seed)
    model = PPO(
        "MlpPolicy", env, clip_range=0.2, ent_coef=0.0, device="cpu", seed=seed, verbose=0,
        **HPARAMS,
    )  # fmt: skip
    model.learn(frames, callback=Record())
    return {"episodes": episodes, "frames": int(model.num_timesteps)}


def _speed_keys(frames: int, overrides: tuple[str, ...] = ()) -> str:
    """The speed keys an arm of ours runs with, as ``train`` resolves them for ``frames``."""
    from firl_torchrl.recipes import compose
    from firl_torchrl.recipes.speed import resolve_speed

    cfg = resolve_speed(
        compose(
            [
                "method=ppo",
                "task=SlopedHopper-12",
                f"collector.frames_per_batch={FPB}",
                f"collector.total_frames={frames}",
                *overrides,
            ]
        )
    )
    return (
        f"`compile={cfg.compile} optim.fused={cfg.optim.fused} "
        f"collector.sync={cfg.collector.sync} collector.num_workers={cfg.collector.num_workers}`"
    )


def _load() -> str:
    return ", ".join(f"{v:.2f}" for v in os.getloadavg())


def _worker(arm: str, frames: int, seed: int) -> dict[str, Any]:
    torch.set_num_threads(1)
    load_before = _load()
    t0 = time.perf_counter()
    if arm == "sb3":
        out = run_sb3(frames, seed)
    else:
        out = run_ours(frames, seed, tuple(ARM_OVERRIDES[arm]))
        out["speed"] = _speed_keys(frames, tuple(ARM_OVERRIDES[arm]))
    out.update(arm=arm, seed=seed, wall_s=time.perf_counter() - t0)
    out.update(load_before=load_before, load_after=_load(), date=time.strftime("%Y-%m-%d %H:%M"))
    print(
        f"{arm} seed {seed}: {out['frames']} frames, {len(out['episodes'])} episodes, "
        f"{out['wall_s']:.0f} s",
        flush=True,
    )
    return out


# --------------------------------------------------------------------------- analysis
def curve(episodes: list, grid: np.ndarray, window: float) -> np.ndarray:
    """Mean return of the episodes that ended in ``(g - window, g]`` for each ``g``."""
    if not episodes:
        return np.full(len(grid), np.nan)
    end = np.array([e[0] for e in episodes], dtype=float)
    ret = np.array([e[1] for e in episodes], dtype=float)
    out = np.full(len(grid), np.nan)
    for k, g in enumerate(grid):
        m = (end > g - window) & (end <= g)
        if m.any():
            out[k] = ret[m].mean()
    return out


def final_return(episodes: list, frames: int) -> float:
    """Mean return of the episodes that ended in the last 10% of the run's frames."""
    rets = [r for f, r, _ in episodes if f > 0.9 * frames]
    return float(np.mean(rets)) if rets else math.nan


#: steps per env between the recipe's segment resets: checkpoint.every * frames_per_batch / num_envs
SEGMENT_STEPS = 10 * FPB // 8


def final_return_length_corrected(episodes: list, frames: int) -> float:
    """:func:`final_return` weighting each episode by ``S / (S - L + 1)``.

    The recorder of ``ours`` drops the episodes cut by a segment reset; an episode of length
    ``L`` fits inside a segment of ``S`` steps with chance ``(S - L + 1) / S``, so long (high
    return) episodes are under-counted. Inverse-probability weights undo that bias.
    """
    eps = [(r, SEGMENT_STEPS / (SEGMENT_STEPS - n + 1)) for f, r, n in episodes if f > 0.9 * frames]
    return sum(r * w for r, w in eps) / sum(w for _, w in eps) if eps else math.nan


def draw(runs: list[dict], frames: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.arange(FPB, frames + 1, FPB, dtype=float)
    window = max(FPB, min(5 * FPB, frames / 10))
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for arm, color in COLORS.items():
        rows = [r for r in runs if r["arm"] == arm]
        if not rows:
            continue
        c = np.stack([curve(r["episodes"], grid, window) for r in rows])
        with np.errstate(all="ignore"):
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                mean, lo, hi = np.nanmean(c, 0), np.nanmin(c, 0), np.nanmax(c, 0)
        label = f"{ARMS[arm]} ({len(rows)} seeds)"
        ax.plot(grid, mean, color=color, label=label)
        ax.fill_between(grid, lo, hi, color=color, alpha=0.2, linewidth=0)
    ax.set_xlabel("frames (env steps)")
    ax.set_ylabel(f"episode return (mean of episodes ending in the last {window:.0f} frames)")
    ax.yaxis.label.set_size(8)
    ax.set_title("Hopper-v5 PPO: mean over seeds, band = min/max over seeds", fontsize=10)
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt_check(chk: dict[str, Any]) -> str:
    return (
        f"compiled model arrays (bodies, geoms, joints, actuators, `qpos0`) max abs diff "
        f"{chk['model_max_abs_diff']:.1e}, timestep equal {chk['timestep_equal']}, frame skip "
        f"equal {chk['frame_skip_equal']}, initial state diff {chk['init_state_max_abs_diff']:.1e},"
        f" reset noise scale equal {chk['reset_noise_equal']}; over {chk['steps']} random-action "
        f"steps from the same gymnasium reset states: observation max abs diff "
        f"{chk['obs_max_abs_diff']:.1e}, reward max abs diff {chk['reward_max_abs_diff']:.1e}, "
        f"termination mismatches {chk['termination_mismatches']}; truncation at "
        f"{chk['max_episode_steps']} steps in both; observations float32 in ours "
        f"({chk['task_obs_dtype']})"
    )


#: short names of the arms in the page's prose
SHORT = {"ours": "ours (sync)", "ours_lag": "ours (overlapped)", "sb3": "SB3"}


def verdict(finals: dict[str, dict[int, float]]) -> tuple[str, bool | None]:
    """Issue 30's rule: the overlapped arm's final return (mean over seeds) lies within SB3's
    seed spread (the min..max of SB3's per-seed final returns). Returns the sentence and
    whether it holds (``None``: an arm has no finished run)."""
    lag = [x for x in finals.get("ours_lag", {}).values() if math.isfinite(x)]
    sb3 = [x for x in finals.get("sb3", {}).values() if math.isfinite(x)]
    if not lag or not sb3:
        return (
            "The rule cannot be applied yet: the overlapped arm or SB3 has no finished run.",
            None,
        )
    m, lo, hi = statistics.mean(lag), min(sb3), max(sb3)
    seeds = f"{len(lag)} overlapped and {len(sb3)} SB3 seeds"
    if lo <= m <= hi:
        return (
            f"**Within SB3's seed spread**: the overlapped arm's mean final return {m:.0f} lies "
            f"in SB3's per-seed range {lo:.0f}..{hi:.0f} ({seeds}).",
            True,
        )
    gap = m - lo if m < lo else m - hi
    side = "below" if m < lo else "above"
    return (
        f"**Outside SB3's seed spread**: the overlapped arm's mean final return {m:.0f} lies "
        f"{abs(gap):.0f} ({abs(gap) / statistics.mean(sb3):.0%} of SB3's mean) {side} SB3's "
        f"per-seed range {lo:.0f}..{hi:.0f} ({seeds}).",
        False,
    )


def _tail(runs: list[dict], arm: str) -> tuple[float, float]:
    """The episodes of an arm's last 10% of frames: mean length, return per step."""
    eps = [e for r in runs if r["arm"] == arm for e in r["episodes"] if e[0] > 0.9 * r["frames"]]
    steps = sum(e[2] for e in eps)
    return steps / max(len(eps), 1), sum(e[1] for e in eps) / max(steps, 1)


def _reading(runs: list[dict], finals: dict, arm: str, seeds: list[int]) -> str:
    mine = [x for x in finals[arm].values() if math.isfinite(x)]
    sb3 = [x for x in finals["sb3"].values() if math.isfinite(x)]
    if not mine or not sb3:
        return f"{SHORT[arm]}: no finished run of it or of SB3; no comparison."
    ratio = statistics.mean(mine) / statistics.mean(sb3)
    overlap = min(mine) <= max(sb3) and min(sb3) <= max(mine)
    t_mine, t_sb3 = _tail(runs, arm), _tail(runs, "sb3")
    corr = [final_return_length_corrected(r["episodes"], r["frames"])
            for r in sorted(runs, key=lambda r: r["seed"]) if r["arm"] == arm]  # fmt: skip
    return (
        f"**{SHORT[arm]}** / SB3, final return (means over seeds): {ratio:.2f}; the per-seed "
        f"ranges {'overlap' if overlap else 'do not overlap'} ({len(mine)} and {len(sb3)} "
        f"seeds). In the last 10% of frames its episodes last {t_mine[0]:.0f} steps on average "
        f"(SB3 {t_sb3[0]:.0f}) at {t_mine[1]:.2f} reward per step (SB3 {t_sb3[1]:.2f}). "
        f"Weighting each of its episodes of length L by {SEGMENT_STEPS} / ({SEGMENT_STEPS} - L"
        f" + 1) (the recorder drops the episodes cut by the recipe's segment resets, which "
        f"under-counts long ones) gives {statistics.mean(corr):.0f} (per seed "
        + ", ".join(f"{c:.0f}" for c in corr)
        + f"), ratio {statistics.mean(corr) / statistics.mean(sb3):.2f}."
    )


def along_the_way(runs: list[dict], frames: int) -> str:
    """The curve (mean over seeds, and min..max) of each arm at 1/3 and 2/3 of the run."""
    window = max(FPB, min(5 * FPB, frames / 10))
    points = [FPB * round(frames * k / 3 / FPB) for k in (1, 2)]
    grid = np.array(points, dtype=float)
    parts = []
    for arm in ARMS:
        rows = [r for r in runs if r["arm"] == arm]
        if not rows:
            continue
        c = np.stack([curve(r["episodes"], grid, window) for r in rows])
        cells = [f"{np.nanmean(c[:, k]):.0f} ({np.nanmin(c[:, k]):.0f}..{np.nanmax(c[:, k]):.0f})"
                 for k in range(len(points))]  # fmt: skip
        parts.append(f"{SHORT[arm]} " + " and ".join(cells))
    return (
        f"Along the way (the curve at {points[0]:,} and {points[1]:,} frames, mean over seeds "
        "and min..max): " + "; ".join(parts) + "."
    )


def write_page(res: dict[str, Any], path: Path, note: str = "") -> str:
    runs, frames, seeds = res["runs"], res["frames"], res["seeds"]
    note = f" {note}" if note else ""
    finals = {a: {r["seed"]: final_return(r["episodes"], r["frames"]) for r in runs if r["arm"] == a}
              for a in ARMS}  # fmt: skip
    rows = []
    for s in seeds:
        cells = [f"{finals[a][s]:.0f}" if s in finals[a] else "not run" for a in ARMS]
        rows.append(f"| {s} | " + " | ".join(cells) + " |")
    agg, spread = [], []
    for a in ARMS:
        v = [x for x in finals[a].values() if math.isfinite(x)]
        sd = statistics.stdev(v) if len(v) > 1 else 0.0
        agg.append(f"{statistics.mean(v):.0f} ± {sd:.0f}" if v else "n/a")
        spread.append(f"{min(v):.0f}..{max(v):.0f}" if v else "n/a")
    rows.append("| mean ± std | " + " | ".join(agg) + " |")
    rows.append("| min..max | " + " | ".join(spread) + " |")
    walls = {a: [r["wall_s"] for r in runs if r["arm"] == a] for a in ARMS}
    wall = "; ".join(
        f"{SHORT[a]} {statistics.mean(w) / 60:.1f} min per run ({min(w) / 60:.1f}-{max(w) / 60:.1f})"
        for a, w in walls.items()
        if w
    )
    loads = "; ".join(
        f"{SHORT[r['arm']]} seed {r['seed']} ({r.get('date', '?')} UTC end): "
        f"{r.get('load_before', '?')} -> {r.get('load_after', '?')}"
        for r in sorted(runs, key=lambda r: r.get("date", ""))
    )
    n_eps = {a: sum(len(r["episodes"]) for r in runs if r["arm"] == a) for a in ARMS}
    seed_args = " ".join(str(s) for s in seeds)
    done = ", ".join(f"{SHORT[a]} {len(finals[a])} of {len(seeds)}" for a in ARMS)
    rule, _ = verdict(finals)
    readings = "\n\n".join(_reading(runs, finals, a, seeds) for a in ("ours_lag", "ours"))
    speed = res.get("speed", {})
    speed = speed if isinstance(speed, dict) else {"ours": speed}
    text = f"""# Learning parity: the `ppo` recipe (sync and overlapped) vs Stable-Baselines3 PPO on Hopper-v5

`python benchmarks/learning_parity.py --frames {res.get("frames_arg", frames)} --seeds {seed_args}`
({res["date"]}): {len(seeds)} seeds x {frames:,} frames per arm ({frames // FPB} batches of {FPB}),
runs finished: {done}. One run at a time (`--workers {res["workers"]}`: the overlapped arm uses
both cores), one torch thread each, CPU, on 2 cores shared with other work, under `nice -n 19`.{note}
Wall time per run, **under that load and not a speed measurement**: {wall}. Load average
(1, 5, 15 min) at each run's start -> end (and the time it ended): {loads}.

![learning curves](img/learning_parity.png)

Final return: the mean undiscounted return (Hopper-v5's own reward) of the episodes that
ended in the last 10% of each run's frames.

| seed | {" | ".join(ARMS[a] for a in ARMS)} |
| --- | ---: | ---: | ---: |
{chr(10).join(rows)}

Episodes finished in all: {", ".join(f"{SHORT[a]} {n_eps[a]}" for a in ARMS)}. The curve at
frame `g` is the mean return of the episodes that ended in the window before `g` (the y label
gives its width); the line is the mean over seeds, the band their min and max.

**The default (issue 30's rule)**: if the overlapped arm's final return lies within SB3's seed
spread, `collector.sync=auto` (the overlapped fast path on long MuJoCo runs) becomes the
default for the MuJoCo tasks. {rule}

{readings}

{along_the_way(runs, frames)}

## Setup

Shared hyperparameters (TorchRL's and SB3's MuJoCo PPO defaults): {FPB} frames per batch,
10 epochs of minibatch 64, Adam lr 3e-4 (eps 1e-5), gamma 0.99, GAE lambda 0.95, clip 0.2,
no entropy bonus, gradient norm clip 0.5, advantage normalisation per minibatch, constant lr
(no annealing), no observation or reward normalisation, separate 64x64 tanh MLPs for actor and
critic, state-independent log-std starting at std 1, one torch thread.

* **ours (sync)** and **ours (overlapped)**: `firl_torchrl.recipes.train` with `method=ppo
  task=SlopedHopper-12 task.id=SlopedHopper-0 collector.total_frames={frames} seed=<s>` and
  `collector.sync=true` (collect, then update: on-policy) or `collector.sync=false` (what
  `collector.sync=auto` resolves to on a MuJoCo run of at least 20 iterations: the next
  batch is collected in a worker process with the weights before the update on the current
  one, a policy lag of one update; PPO's ratio is against the recorded behaviour
  log-probabilities). The speed keys as the runs resolve them: sync
  {speed.get("ours", "not recorded")}, overlapped {speed.get("ours_lag", "not recorded")}
  (the compiled loss and fused Adam equal the eager for-loop path within float32 rounding).
  The recipe's Hopper task node (the `ppo` method does no Finsler shaping and no fall
  penalty; the monitoring transforms only add keys) on the registry's `SlopedHopper-0`, 8
  batched sims x 256 steps per batch. The recipe logs no episode return for `ppo`
  (`train/reward` is the mean per-step reward of a batch), so the script wraps the recipe's
  collector (`graph.make_collector`) with a recorder that reads `("next", "reward")` and
  `("next", "done")` of each batch and sums each finished episode; the training graph is
  untouched. The recipe re-seeds and resets its envs every `checkpoint.every` = 10
  iterations (its resume design); the episodes cut there are dropped from the curve (and are
  bootstrapped as truncations in training).
* **sb3**: `PPO("MlpPolicy", make_vec_env("Hopper-v5", n_envs=1, seed=<s>), n_steps=2048,
  batch_size=64, n_epochs=10, learning_rate=3e-4, gamma=0.99, gae_lambda=0.95,
  clip_range=0.2)`, returns from SB3's `Monitor` through a callback.

Each finished run is one JSON file in `--raw-dir` (default `benchmarks/results/learning_parity/`, committed;
`<arm>_seed<s>_<frames>.json`, with its wall time and load average); a rerun of the command
skips the finished runs, so a killed invocation resumes run by run.

**Why `SlopedHopper-0`.** The recipe trains on a registry task; `SlopedHopper-<deg>` at 0
degrees is the flat stock scene built from gymnasium's own `hopper.xml` and stepped by the
batched backend that reimplements gymnasium v5's rules (`firl_torchrl.envs.batched`). The
script checks it against `gymnasium.make("Hopper-v5")` before training
(`check_stock_hopper`): {_fmt_check(res["check"])}. (The largest model difference is in the
joint limits: the generated MJCF writes them in radians with six digits, e.g. `-2.61799` for
-150 degrees; everything else agrees to round-off.) So both arms see the same dynamics,
observation and reward; the differences left are the arms' own (below).

## Known differences between the arms

* Policy lag: ours (overlapped) collects batch k with the weights before the update on batch
  k - 1 (docs/recipes.md, "Speed"); ours (sync) and SB3 are on-policy.
* Policy head: ours is a TanhNormal (the TorchRL PPO MuJoCo example's), SB3 a Gaussian whose
  samples are clipped to the action box.
* Parallelism: ours collects 8 sims x 256 steps, SB3 1 env x 2048 steps (same frames per
  update; GAE traces are cut at 256 steps in ours and bootstrapped from the critic).
* Critic loss weight: ours `critic_coeff=0.25` on the squared error (TorchRL's recipe),
  SB3 `vf_coef=0.5` on the MSE; actor and critic are separate networks in both and share
  one Adam and one gradient-norm clip, so the weight matters mainly through the joint clip
  (Adam rescales each parameter's gradient).
* Initialisation: both orthogonal with zero biases; SB3 hidden gain sqrt(2), policy output
  0.01, value output 1; ours (TorchRL's PPO example) gain 1.0 on every actor layer and the
  critic's hidden layers, 0.01 on the critic output.
* Segment resets: ours re-seeds and resets all 8 sims every 10 iterations ({SEGMENT_STEPS} steps
  per sim; the recipe's bit-exact resume design), cutting about one episode per sim per
  segment (bootstrapped like a truncation); SB3 never resets mid-episode.
* Truncation: both bootstrap the value at the 1000-step time limit (SB3 adds
  `gamma * V(terminal_observation)` for `TimeLimit.truncated`; TorchRL's GAE uses
  `terminated`, not `done`).
"""
    path.write_text(text, encoding="utf-8")
    return text


def _run_path(raw_dir: Path, arm: str, seed: int, frames: int) -> Path:
    return raw_dir / f"{arm}_seed{seed}_{frames}.json"


def collect(args: argparse.Namespace, frames: int) -> dict[str, Any]:
    """Run the (arm, seed) jobs not yet in ``--raw-dir``, one JSON file per finished run.

    A killed invocation restarts from the finished runs: each run's episodes are written to
    ``<raw-dir>/<arm>_seed<s>_<frames>.json`` when it ends, and a run whose file exists is
    not run again. Returns the page's input, every requested run found in ``--raw-dir``.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    args.raw_dir.mkdir(parents=True, exist_ok=True)
    meta_path = args.raw_dir / f"meta_{frames}.json"
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
    else:
        check = check_stock_hopper()
        print("env check:", check, flush=True)
        meta = {"check": check, "speed": {a: _speed_keys(frames, tuple(o))
                                          for a, o in ARM_OVERRIDES.items()}}  # fmt: skip
        meta_path.write_text(json.dumps(meta))
    # seed-major order, so that an interrupted invocation leaves whole seeds of every arm
    jobs = [(a, frames, s) for s in args.seeds for a in args.arms]
    todo = [j for j in jobs if not _run_path(args.raw_dir, j[0], j[2], frames).exists()]
    print(f"{len(jobs) - len(todo)} of {len(jobs)} runs finished in {args.raw_dir}", flush=True)
    t0 = time.perf_counter()
    if todo:
        with ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn")) as pool:
            futures = [pool.submit(_worker, *job) for job in todo]
            for fut in as_completed(futures):
                run = fut.result()
                path = _run_path(args.raw_dir, run["arm"], run["seed"], frames)
                tmp = path.with_suffix(".tmp")
                tmp.write_text(json.dumps(run))
                tmp.replace(path)
    runs = [
        json.loads(_run_path(args.raw_dir, a, s, frames).read_text())
        for a, _, s in jobs
        if _run_path(args.raw_dir, a, s, frames).exists()
    ]
    loads = sorted((r["date"], r["load_before"], r["load_after"]) for r in runs)
    res = {"frames": frames, "frames_arg": args.frames, "seeds": args.seeds, "runs": runs}
    res.update(workers=args.workers, check=meta["check"], speed=meta["speed"])
    res.update(date=loads[-1][0][:10] if loads else time.strftime("%Y-%m-%d"))
    res["load_before"] = loads[0][1] if loads else _load()
    res["load_after"] = loads[-1][2] if loads else _load()
    res["wall_s"] = sum(r["wall_s"] for r in runs)
    res["invocation_wall_s"] = time.perf_counter() - t0
    return res


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=300_000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--arms", nargs="+", default=list(ARMS), choices=list(ARMS))
    p.add_argument(
        "--workers", type=int, default=1, help="runs at a time (the lag arm uses 2 cores)"
    )
    p.add_argument("--raw-dir", type=Path, default=ROOT / "benchmarks" / "results" / "learning_parity",
                   help="one JSON file per finished run; a rerun skips the finished ones")  # fmt: skip
    p.add_argument("--raw", type=Path, default=Path(tempfile.gettempdir()) / "learning_parity.json",
                   help="all runs in one file (written after collection; --from-raw reads it)")  # fmt: skip
    p.add_argument("--from-raw", action="store_true", help="redraw the page from --raw")
    p.add_argument("--note", default="", help="a sentence added to the page's first paragraph")
    p.add_argument("--page", type=Path, default=ROOT / "docs" / "bench_learning_parity.md")
    p.add_argument("--figure", type=Path, default=ROOT / "docs" / "img" / "learning_parity.png")
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.from_raw:
        res = json.loads(args.raw.read_text())
    else:
        res = collect(args, max(1, args.frames // FPB) * FPB)
        args.raw.write_text(json.dumps(res))
        print(f"raw episodes: {args.raw_dir} (all runs: {args.raw})")
    draw(res["runs"], res["frames"], args.figure)
    print(write_page(res, args.page, args.note))


if __name__ == "__main__":
    main()
