r"""Which event head can be calibrated on a MuJoCo task's falls? An offline study on one policy.

docs/notes/2026-12-25_head-features.md. The head of pilot B (SlopedHopper-12-wind) predicted
41.7 falls where 130 happened (benchmarks/head_reliability.py). This study separates the
head's features from its online training: a trained ``method=firl`` run's policy (sampling, as
in training) runs ``--frames`` transitions in its training env twice, on two env seeds (a
training set and a held-out set). Fresh classifiers of ``p(fall | x, a)`` are then trained on
the first set in the recipe's regime (chunks of 2,048 transitions in the order collected, each
seen for 10 epochs of 32 minibatches of 64, Adam at 3e-4, the prior-corrected cross-entropy
with the recipe's ``event_weight``), and every head (the run's own, as trained online, and the
fresh ones) is scored on the held-out set: predicted against observed falls, the Brier score
against the constant predictor's, the mean log loss, and the reliability bins.

::

    python studies/head_features.py --run <firl run folder> [--frames 100000] \
        [--variants rff64@4,rff64@1,rff0] [--epochs 10]

A variant ``rff<m>@<s>`` is the recipe's separate classifier (``make_risk_premium_critic``'s
``event_net="separate"``, 64x64 tanh) on ``[obs, a]`` plus ``m`` random Fourier features of
the observation at scale ``s`` (``rff0``: none). Prints one markdown table.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))


def collect(run: Path, frames: int, seed: int) -> dict:
    """``frames`` transitions of the run's policy in its training env (seed ``seed``): the
    critic's inputs ``z = [obs, a]``, the next-step fall flag and the run's own ``p_hat``."""
    from omegaconf import OmegaConf
    from tensordict import TensorDict
    from torchrl.envs import VecNormV2
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from firl_torchrl.recipes import graph
    from firl_torchrl.recipes.checkpoint import load_checkpoint
    from firl_torchrl.recipes.train import build_modules

    ckpt = load_checkpoint(run)
    cfg = OmegaConf.create(ckpt["config"])
    if cfg.method.name != "firl":
        raise SystemExit(f"{run}: a method=firl run is needed, got method={cfg.method.name}")
    actor, critic, loss, _ = build_modules(cfg, int(cfg.seed))
    loss.load_state_dict(ckpt["loss"])
    stats = None if ckpt.get("obs_norm") is None else TensorDict(ckpt["obs_norm"], []).clone()
    env = graph.make_env_factory(cfg, seed, obs_norm=stats)()
    for t in env.transform:
        if isinstance(t, VecNormV2):
            t.freeze()
    steps = max(1, math.ceil(frames / env.batch_size.numel()))
    k = loss.tensor_keys
    net = loss.critic_network
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        roll = env.rollout(steps, actor, break_when_any_done=False)
        # time-major, so that the chunks below follow the order of collection
        flat = roll.transpose(0, -1).reshape(-1) if roll.ndim > 1 else roll
        head = net.head(flat.select(*net.in_keys))
        obs = net._obs(flat)
        z = torch.cat((obs, net._action(flat.get(net.action_key), obs)), -1)
    event = flat[("next", *(k.event if isinstance(k.event, tuple) else (k.event,)))]
    env.close()
    return {
        "z": z,
        "event": event.reshape(-1).float(),
        "p_run": torch.sigmoid(head[k.event_logit]).reshape(-1),
        "cfg": cfg,
        "in_features": obs.shape[-1],
        "action_dim": z.shape[-1] - obs.shape[-1],
    }


def make_classifier(in_features: int, action_dim: int, m: int, scale: float, seed: int):
    """The recipe's separate event classifier with ``m`` Fourier features at ``scale``."""
    from firl_torchrl.modules import make_risk_premium_critic

    torch.manual_seed(seed)
    critic = make_risk_premium_critic(
        in_features=in_features,
        action_dim=action_dim,
        event_net="separate",
        event_fourier_features=m,
        event_fourier_scale=scale if m else 1.0,
        seed=seed,
    )
    return critic.head_net.classifier


def train(clf, z, event, weight: float, epochs: int, chunk: int = 2048, mb: int = 64) -> None:
    """The recipe's regime: each chunk of ``chunk`` transitions (in collection order) seen for
    ``epochs`` epochs of shuffled minibatches of ``mb``; Adam 3e-4 (eps 1e-5)."""
    from firl_torchrl.objectives.premium import event_bce

    opt = torch.optim.Adam(clf.parameters(), lr=3e-4, eps=1e-5)
    g = torch.Generator().manual_seed(0)
    for start in range(0, z.shape[0] - chunk + 1, chunk):
        zc, ec = z[start : start + chunk], event[start : start + chunk]
        for _ in range(epochs):
            for idx in torch.randperm(chunk, generator=g).split(mb):
                loss = event_bce(clf(zc[idx]).squeeze(-1), ec[idx], weight).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()


def score(p: torch.Tensor, event: torch.Tensor) -> dict:
    """Predicted and observed falls, Brier (and the constant predictor's), mean log loss."""
    p, e = p.double(), event.double()
    base = float(e.mean())
    q = p.clamp(1e-12, 1 - 1e-12)
    return {
        "predicted": float(p.sum()),
        "observed": int(e.sum()),
        "brier": float(((p - e) ** 2).mean()),
        "brier0": base * (1 - base),
        "logloss": float(-(e * q.log() + (1 - e) * (1 - q).log()).mean()),
        "logloss0": -(base * math.log(base) + (1 - base) * math.log(1 - base)) if base else 0.0,
    }


def main(argv=None) -> int:
    from head_reliability import reliability_table

    a = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    a.add_argument("--run", type=Path, required=True)
    a.add_argument("--frames", type=int, default=100_000)
    a.add_argument("--variants", default="rff64@4,rff64@1,rff0")
    a.add_argument("--epochs", type=int, default=10)
    a.add_argument("--seed", type=int, default=0)
    args = a.parse_args(argv)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    tr = collect(args.run, args.frames, 30_000 + args.seed)
    te = collect(args.run, args.frames, 40_000 + args.seed)
    print(
        f"{args.run}: train {tr['z'].shape[0]:,} transitions ({int(tr['event'].sum())} falls), "
        f"held-out {te['z'].shape[0]:,} ({int(te['event'].sum())} falls), "
        f"{time.perf_counter() - t0:.0f} s",
        flush=True,
    )
    weight = float(tr["cfg"].method.loss.event_weight)
    rows = [("the run's head (trained online)", score(te["p_run"], te["event"]), te["p_run"])]
    for v in args.variants.split(","):
        m, _, s = v.removeprefix("rff").partition("@")
        m, s = int(m), float(s or 1.0)
        clf = make_classifier(tr["in_features"], tr["action_dim"], m, s, args.seed)
        t1 = time.perf_counter()
        train(clf, tr["z"], tr["event"], weight, args.epochs)
        with torch.no_grad():
            p = torch.sigmoid(clf(te["z"]).squeeze(-1))
        rows.append((f"fresh {v}, {args.epochs} epochs per chunk", score(p, te["event"]), p))
        print(f"{v}: trained in {time.perf_counter() - t1:.0f} s", flush=True)
    print(
        "\n| head | predicted falls | observed | Brier (constant) | log loss (constant) |\n"
        "| --- | ---: | ---: | --- | --- |"
    )
    for name, s, _ in rows:
        print(
            f"| {name} | {s['predicted']:.1f} | {s['observed']} | {s['brier']:.3g} "
            f"({s['brier0']:.3g}) | {s['logloss']:.4g} ({s['logloss0']:.4g}) |"
        )
    for name, _, p in rows:
        print(f"\n{name}:\n\n| p_hat bin | n | mean p_hat | observed | falls | predicted |")
        print("| --- | ---: | ---: | --- | ---: | ---: |")
        for r in reliability_table(p, te["event"], 8):
            print(
                f"| {r['bin']} | {r['n']:,} | {r['predicted']:.4f} | {r['observed']:.4f} "
                f"[{r['low']:.4f}, {r['high']:.4f}] | {r['events']} | {r['expected_events']:.1f} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
