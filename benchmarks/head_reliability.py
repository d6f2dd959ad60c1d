r"""The event head judged against what it estimates: a reliability diagram of ``p(fall | x, a)``.

MuJoCo has no exact fall law, so the head of a trained ``method=firl`` run is held against
the observed frequency of its event: the trained policy (sampling its actions, as in
training) runs ``--frames`` transitions in the run's own training env (the task's gusts, the
frozen observation statistics of the run), and every transition's predicted ``p_hat(x_t,
a_t)`` is binned against whether ``x_{t+1}`` is a fall. A calibrated head puts every bin on
the diagonal; a head that under-prices rare falls sits below it in the high bins, and its
total predicted falls fall short of the observed count. Beside it: the premium's share of the
reward per step (``mean |kappa| / mean |r|`` of the shaped reward ``r``, the estimator's own
``kappa`` on the collected batches), and the Brier score against the constant predictor.

::

    python benchmarks/head_reliability.py --run <firl run folder> [--frames 100000] \
        [--bins 10] [--out docs/img/head_reliability_<task>.png]

Writes the figure and prints the table (markdown) for the dated note that quotes it.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parents[1]


def reliability_table(p_hat: torch.Tensor, event: torch.Tensor, bins: int = 10) -> list[dict]:
    """Per bin of ``p_hat`` (edges on a log scale from ``1e-4`` to 1, the first bin holding
    everything below): count, mean predicted probability, observed event frequency and its
    Wilson 95% interval.

    Examples:
        >>> p = torch.tensor([0.001, 0.002, 0.5, 0.6])
        >>> e = torch.tensor([0.0, 0.0, 1.0, 0.0])
        >>> [r["n"] for r in reliability_table(p, e, bins=2)]
        [2, 2]
    """
    from firl_torchrl.evaluation.intervals import wilson_interval

    p_hat, event = p_hat.reshape(-1).double(), event.reshape(-1).double()
    edges = torch.logspace(-4, 0, bins + 1, dtype=torch.float64)
    edges[0], edges[-1] = 0.0, 1.0 + 1e-12
    idx = torch.bucketize(p_hat, edges[1:-1], right=True)
    rows = []
    for b in range(bins):
        mask = idx == b
        n = int(mask.sum())
        if n == 0:
            continue
        k = int(event[mask].sum())
        lo, hi = wilson_interval(k, n)
        rows.append(
            {
                "bin": f"[{edges[b]:.4g}, {min(float(edges[b + 1]), 1.0):.4g})",
                "n": n,
                "predicted": float(p_hat[mask].mean()),
                "observed": k / n,
                "low": lo,
                "high": hi,
                "events": k,
                "expected_events": float(p_hat[mask].sum()),
            }
        )
    return rows


def collect(run: Path, frames: int, seed: int) -> dict[str, Any]:
    """``frames`` transitions of the run's trained policy in its training env: ``p_hat``,
    the event flag, ``kappa`` and the shaped reward, flat."""
    from omegaconf import OmegaConf
    from tensordict import TensorDict
    from torchrl.envs import VecNormV2
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from firl_torchrl.recipes import graph
    from firl_torchrl.recipes.checkpoint import load_checkpoint
    from firl_torchrl.recipes.train import build_modules

    ckpt = load_checkpoint(run)
    if "loss" not in ckpt:
        raise SystemExit(f"{run}: needs the run's checkpoint.pt (the critic), not its policy.pt")
    cfg = OmegaConf.create(ckpt["config"])
    if cfg.method.name != "firl":
        raise SystemExit(f"{run}: a method=firl run is needed, got method={cfg.method.name}")
    actor, critic, loss, _ = build_modules(cfg, seed)
    loss.load_state_dict(ckpt["loss"])
    stats = None if ckpt.get("obs_norm") is None else TensorDict(ckpt["obs_norm"], []).clone()
    env = graph.make_env_factory(cfg, seed + 20_000, obs_norm=stats)()
    for t in env.transform:
        if isinstance(t, VecNormV2):
            t.freeze()  # the run's final statistics, as its evaluation uses them
    steps = max(1, math.ceil(frames / env.batch_size.numel()))
    k = loss.tensor_keys
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        # (break_when_any_done=False: a finished sim resets and goes on, as in training)
        roll = env.rollout(steps, actor, break_when_any_done=False)
        loss.value_estimator(roll)
        flat = roll.reshape(-1)
        head = loss.critic_network.head(flat.select(*loss.critic_network.in_keys))
    out = {
        "p": torch.sigmoid(head[k.event_logit]).reshape(-1),
        "event": roll[("next", *_tuple(k.event))].reshape(-1).float(),
        "kappa": roll[k.kappa].reshape(-1),
        "reward": roll["next", "reward"].reshape(-1),
    }
    env.close()
    return out | {"cfg": cfg}


def _tuple(key) -> tuple:
    return key if isinstance(key, tuple) else (key,)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", type=Path, required=True, help="a method=firl run folder")
    p.add_argument("--frames", type=int, default=100_000)
    p.add_argument("--bins", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--out", type=Path, help="the figure (default docs/img/head_reliability_<task>.png)"
    )
    a = p.parse_args(argv)
    data = collect(a.run, a.frames, a.seed)
    cfg = data["cfg"]
    rows = reliability_table(data["p"], data["event"], a.bins)
    n = data["p"].numel()
    events = float(data["event"].sum())
    base = events / n
    brier = float(((data["p"] - data["event"]) ** 2).mean())
    brier0 = base * (1 - base)
    share = float(data["kappa"].abs().mean() / data["reward"].abs().mean().clamp_min(1e-12))
    print(f"run {a.run} ({cfg.task.id}, seed {cfg.seed}): {n:,} transitions, {int(events)} falls")
    print(f"predicted falls {float(data['p'].sum()):.1f} against {int(events)} observed")
    print(f"Brier {brier:.3g} against the constant predictor's {brier0:.3g}")
    print(f"premium share of the reward per step: mean |kappa| / mean |r| = {share:.3g}")
    print("")
    print(
        "| p_hat bin | transitions | mean p_hat | observed fall frequency [Wilson 95%] | falls | predicted |"
    )
    print("| --- | ---: | ---: | --- | ---: | ---: |")
    for r in rows:
        print(
            f"| {r['bin']} | {r['n']:,} | {r['predicted']:.4f} | {r['observed']:.4f} "
            f"[{r['low']:.4f}, {r['high']:.4f}] | {r['events']} | {r['expected_events']:.1f} |"
        )
    out = a.out or ROOT / "docs" / "img" / f"head_reliability_{cfg.task.id}.png"
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.8, 4.2))
    x = [r["predicted"] for r in rows]
    y = [r["observed"] for r in rows]
    err = [[r["observed"] - r["low"] for r in rows], [r["high"] - r["observed"] for r in rows]]
    lo = max(1e-5, min(x + [v for v in y if v > 0]) / 2)
    ax.plot([lo, 1], [lo, 1], color="0.6", lw=1, label="calibrated")
    ax.errorbar(x, [max(v, lo) for v in y], yerr=err, fmt="o", capsize=3, label="head")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("predicted p(fall | x, a)")
    ax.set_ylabel("observed next-step fall frequency")
    ax.set_title(f"{cfg.task.id}, seed {cfg.seed}: {n:,} transitions", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    print(f"\nfigure: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
