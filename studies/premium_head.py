"""The risk-premium learner's event head against the exact fall probability, and its path.

Trains ``method=firl`` on ``DirectionalTerrain-contour`` (the demo PRESET, ``--frames``
frames) with one event-head variant, then

* **probes the head against the truth at the visited pairs**: 128 robots x 200 steps of the
  trained policy (stochastic, the training distribution, and deterministic), the head's
  ``p_hat(fall | x_t, a_t)`` against the env's own law, ``slip_prob`` times the indicator that
  the robot's next position ``x_{t+1}`` lies in the slip disc (the fall is drawn there);
  reported: the mean ``p_hat`` on pairs whose truth is ``slip_prob`` (target: within 30% of
  it), the share of pairs 1 m or more outside the disc with ``p_hat >= 0.001`` and their 99th
  percentile (target: below 0.001), and the mean ``|kappa|`` on pairs whose truth is 0 against
  the mean ``|r|`` per step (target: within 1%);
* **evaluates** 300 deterministic episodes (evaluation seed ``10000 + seed``): success, fall.

The disc's centre, radius and ``slip_prob`` are read from the env for the truth only; the
learner never sees them. One JSON line per run (``--out``/``runs.jsonl``); ``--variant`` names
an entry of :data:`VARIANTS` (overrides of the recipe).

    python studies/premium_head.py --variant separate --seed 0 [--alpha 0.1] [--frames 491520]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from firl_torchrl.envs import make_env
from firl_torchrl.envs.directional import DirectionalTerrain
from firl_torchrl.recipes import graph
from firl_torchrl.recipes.checkpoint import load_checkpoint
from firl_torchrl.recipes.compare import evaluate_checkpoint
from firl_torchrl.recipes.config import compose
from firl_torchrl.recipes.demo import PRESET
from firl_torchrl.recipes.train import build_modules, train

ROOT = Path(__file__).resolve().parents[1]


def _v(
    net="separate",
    fourier=64,
    weight=10.0,
    entropy=0.03,
    activation=None,
    memory=0,
    entropy_final=None,
    anneal_frac=1.0,
    premium="online",
    polyak=0.98,
    logit_init=-5.0,
    lmbda=0.95,
    start_noise=0.25,
    memory_writer="fifo",
    head_epochs=None,
    head_lr=1.0,
    scale=4.0,
):
    """The complete overrides of one variant (every option set, whatever the recipe's default):
            ``entropy`` is the entropy bonus at the start, annealed linearly to ``entropy_final`` over
            the first ``anneal_frac`` of the iterations (``None``: constant); ``premium``: kappa from
            the ``online`` head or the ``target`` critic's (Polyak factor ``polyak`` per update);
            ``start_noise``: the training envs' start half-width per axis
            (``task.train_env_kwargs.start_noise``; evaluation always uses the env's 0.25 m). The
            default 0.25 keeps the variants measured before the task trained on spread starts
            (2026-12-24) what they were; ``memory_writer``: the event memory's ``fifo`` (newest pairs) or
            ``reservoir`` (a uniform sample of every pair seen); ``head_epochs``: the PPO epochs per batch
        in which the event head trains (``None``: all of them); ``head_lr``: the head's learning rate
    as a multiple of ``optim.lr`` (``optim.head_lr_scale``); ``scale``: the Fourier features'
    frequency scale per unit (``method.event_head.fourier_scale``)."""
    return [
        f"++task.train_env_kwargs.start_noise={start_noise}",
        f"method.value.premium_params={premium}",
        f"method.loss.target_head={'true' if premium == 'target' else 'false'}",
        f"method.event_head.logit_init={logit_init}",
        f"ppo.lmbda={lmbda}",
        f"method.target_polyak={polyak}",
        f"ppo.entropy_final={'null' if entropy_final is None else entropy_final}",
        f"ppo.entropy_anneal_frac={anneal_frac}",
        f"method.event_head.net={net}",
        f"method.event_head.fourier_features={fourier}",
        f"method.event_head.fourier_scale={scale}",
        f"method.event_head.activation={activation or 'null'}",
        f"method.loss.event_weight={weight}",
        f"method.loss.entropy_coeff={entropy}",
        f"method.loss.event_replay={memory}",
        f"method.loss.event_replay_writer={memory_writer}",
        f"method.loss.head_epochs={'null' if head_epochs is None else head_epochs}",
        f"optim.head_lr_scale={head_lr}",
    ]


#: event-head variants: recipe overrides on top of ``method=firl`` (``firl``: the recipe as
#: shipped, i.e. ``rff4_w10_ent03_st15`` since 2026-12-24 and ``rff4_w10_ent03`` before, when
#: the task trained on its own +-0.25 m starts: each row records ``train_start_noise``, absent
#: from the rows written before, which trained on 0.25; ``landed``: the learner of 2026-12-18,
#: one MLP for the event logit and both branch means, plain BCE, no entropy bonus)
VARIANTS: dict[str, list[str]] = {
    "firl": [],
    "landed": _v("shared", 0, 1.0, 0.0),
    "separate": _v(fourier=0, weight=1.0, entropy=0.0),
    "separate_w10": _v(fourier=0, entropy=0.0),
    "relu_w10": _v(fourier=0, entropy=0.0, activation="relu"),
    "rff4": _v(weight=1.0, entropy=0.0),
    "rff4_w10": _v(entropy=0.0),
    "rff4_w30": _v(weight=30.0, entropy=0.0),
    "rff4_w100": _v(weight=100.0, entropy=0.0),
    "rff4_w10_ent": _v(entropy=0.01),
    "rff4_w10_ent03": _v(),
    "rff4_w30_mem": _v(weight=30.0, entropy=0.0, memory=131072),
    "rff4_w10_mem_ent03": _v(memory=131072),
    "rff4_w10_ent05": _v(entropy=0.05),
    "rff4_w30_ent03": _v(weight=30.0),
    # the entropy bonus annealed: exploration while the head learns, commitment after
    "rff4_w10_ent10to03_h": _v(entropy=0.1, entropy_final=0.03, anneal_frac=0.5),
    "rff4_w10_ent10to0": _v(entropy=0.1, entropy_final=0.0),
    "rff4_w10_ent20to03_h": _v(entropy=0.2, entropy_final=0.03, anneal_frac=0.5),
    # kappa from the Polyak-averaged head: the online head's p swings 10-20x between
    # iterations on the crossing seeds
    "rff4_w10_ent03_thead": _v(premium="target"),
    "rff4_w10_ent03_thead995": _v(premium="target", polyak=0.995),
    # the event prior: sigmoid(-5) = 0.7% per step charges a near-uniform premium (a time
    # cost) until the head has seen the falls; sigmoid(-9) = 0.012% charges almost none
    "rff4_w10_ent03_p9": _v(logit_init=-9.0),
    "rff4_w10_ent03_p9_thead": _v(logit_init=-9.0, premium="target"),
    # the advantage's variance: the outward signal at the disc's edge is a correlation of
    # 0.02-0.05 with the advantage (docs/risk_measurements.md); a lower GAE lambda leans on V instead
    "rff4_w10_ent03_lam09": _v(lmbda=0.9),
    "rff4_w10_ent03_lam08": _v(lmbda=0.8),
    # training starts spread over +-1 / +-1.5 m per axis (evaluation: the task's +-0.25 m)
    "rff4_w10_ent03_st10": _v(start_noise=1.0),
    "rff4_w10_ent03_st15": _v(start_noise=1.5),
    "rff4_w10_ent03_st25": _v(start_noise=2.5),
    # the spread starts with the event memory: the whole run's (x, a, event) pairs (524,288 >=
    # the 491,520 frames at 4x the demo budget), or its last 32 batches (131,072); the
    # detouring runs without one forget the disc
    "rff4_w10_ent03_st15_mem": _v(start_noise=1.5, memory=524288),
    "rff4_w10_ent03_st15_mem131k": _v(start_noise=1.5, memory=131072),
    "rff4_w10_ent03_st15_mem2m": _v(start_noise=1.5, memory=2097152),
    # a reservoir of 524,288 pairs: a uniform sample of the whole run, however long
    "rff4_w10_ent03_st15_res": _v(start_noise=1.5, memory=524288, memory_writer="reservoir"),
    # the head trained in the first one or two PPO epochs of each batch only (its share of the
    # update / 4 or / 2)
    "rff4_w10_ent03_st15_he1": _v(start_noise=1.5, head_epochs=1),
    "rff4_w10_ent03_st15_he2": _v(start_noise=1.5, head_epochs=2),
    # a faster head: its learning rate 4x with one head epoch (as many Adam steps' travel as the
    # recipe's four epochs), 3x in every epoch
    "rff4_w10_ent03_st15_he1_hlr4": _v(start_noise=1.5, head_epochs=1, head_lr=4.0),
    "rff4_w10_ent03_st15_hlr3": _v(start_noise=1.5, head_lr=3.0),
    # a sharper event head (Fourier scale 8 per unit: details of about 0.125 m): at alpha 0.25
    # the crossing runs whose head under-reads the disc are the ones that skim its edge
    "rff8_w10_ent03_st15": _v(start_noise=1.5, scale=8.0),
    # ppo_finsler as measured before 2026-12-24 (starts +-0.25 m), and on the spread starts
    "ppo_finsler": ["++task.train_env_kwargs.start_noise=0.25"],
    "ppo_finsler_st15": ["++task.train_env_kwargs.start_noise=1.5"],
}


class _OracleEvent(torch.nn.Module):
    """Control, not a learner: the event logit from the env's own zone (``slip_prob`` where
    the position one step ahead, ``x + v dt``, lies in the disc, else 1e-6), switched on after
    ``after`` calls of the head (the learned head before then); ``y_other``, ``y_event`` are
    learned."""

    def __init__(self, learned, zone, after: int = 0):
        super().__init__()
        self.learned, self.zone, self.after = learned, zone, after
        self.register_buffer("calls", torch.zeros((), dtype=torch.long))

    def forward(self, z):
        out = self.learned(z)
        if torch.is_grad_enabled():  # the loss's calls (the estimator's run without gradients)
            self.calls += 1
        if int(self.calls) < self.after:
            return out
        cx, cy, r, ps, dt = self.zone
        x, y = z[..., 0] + dt * z[..., 2], z[..., 1] + dt * z[..., 3]
        p = torch.where(torch.hypot(x - cx, y - cy) < r, ps, 1e-6)
        return torch.cat([torch.logit(torch.full_like(x, 1.0) * p)[..., None], out[..., 1:]], -1)


#: the loss's head calls per iteration of the PRESET: 4 epochs x 8 minibatches
_CALLS_PER_ITERATION = 32


def _register_oracle(after_iterations: int, base: str = "landed") -> str:
    """Register the oracle critic: ``base="landed"`` wraps the default premium critic (the
    landed learner's shared head), ``"recipe"`` the recipe's own (``method.critic=premium``
    with its ``method.event_head``)."""
    from firl_torchrl.modules import make_risk_premium_critic

    name = f"oracle_after{after_iterations}" + ("" if base == "landed" else f"_{base}")
    if name in graph.CRITICS:
        return name

    @graph.register_critic(name)
    def _build(env, cfg):
        if base == "recipe":
            c = graph.CRITICS["premium"].build(env, cfg)
        else:
            c = make_risk_premium_critic(
                in_features=env.observation_spec["observation"].shape[-1],
                action_spec=env.action_spec,
                num_cells=list(cfg.hidden),
            )
        ref = contour_base(env)
        zone = (*ref.slip_center, ref.slip_radius, ref.slip_prob, ref.dt)
        c.head_net = _OracleEvent(c.head_net, zone, after_iterations * _CALLS_PER_ITERATION)
        return c

    return name


def contour_base(env) -> DirectionalTerrain:
    """The DirectionalTerrain under ``env``'s transforms (``base_env`` down to it): the slip
    disc's centre, radius and ``slip_prob`` are read from it for the truth only."""
    base = env
    while not isinstance(base, DirectionalTerrain) and hasattr(base, "base_env"):
        base = base.base_env
    if not isinstance(base, DirectionalTerrain):
        raise TypeError(f"env must wrap a DirectionalTerrain, got {type(base).__name__}.")
    return base


def recipe(variant: str, seed: int, alpha: float, frames: int, task: str, run_dir: str):
    method = "ppo_finsler" if variant.startswith("ppo_finsler") else "firl"
    overrides = [
        f"method={method}",
        f"task={task}",
        f"seed={seed}",
        "progress=false",
        f"run_dir={run_dir}",
        *[p for p in PRESET if not p.startswith("collector.total_frames")],
        f"collector.total_frames={frames}",
    ]
    if variant.startswith("oracle_after"):
        # a control on the landed learner: its event logit replaced by the env's zone
        after = int(variant[len("oracle_after") :])
        overrides += [*VARIANTS["landed"], f"method.critic={_register_oracle(after)}"]
    elif variant == "st15_oracle":
        # the same control on the recipe (spread starts, its own head), from the first update
        overrides += [
            *VARIANTS["rff4_w10_ent03_st15"],
            f"method.critic={_register_oracle(0, 'recipe')}",
        ]
    else:
        overrides += [*VARIANTS[variant]]
    if method == "firl":
        overrides += [f"method.loss.alpha={alpha}"]
    return compose(overrides)


@torch.no_grad()
def probe(run_dir: str, seed: int, steps: int = 200, envs: int = 128) -> dict:
    ck = load_checkpoint(run_dir)
    cfg = OmegaConf.create(ck["config"])
    actor, critic, loss, est = build_modules(cfg, seed)
    loss.load_state_dict(ck["loss"])
    if not hasattr(critic, "head"):
        return {}
    env = make_env(
        cfg.task.id,
        num_envs=envs,
        seed=20000 + seed,
        **OmegaConf.to_container(cfg.task.env_kwargs, resolve=True),
    )
    base = contour_base(env)
    cx, cy = (float(v) for v in base.slip_center)
    r, ps = float(base.slip_radius), float(base.slip_prob)
    out = {}
    # the head the estimator reads kappa from (the target critic's with premium_params=target)
    target = getattr(est, "premium_params", "online") == "target"
    critic = loss.target_critic_network if target else loss.critic_network
    with torch.no_grad():  # (the head read from the critic module itself)
        for mode, et in (("stoch", ExplorationType.RANDOM), ("det", ExplorationType.DETERMINISTIC)):
            with set_exploration_type(et):
                td = env.rollout(steps, actor, break_when_any_done=False)
            td = td.reshape(-1)
            pairs = TensorDict(
                {"observation": td["observation"], "action": td["action"]}, td.batch_size
            )
            h = critic.head(pairs.clone())
            p_hat = torch.sigmoid(h.get(loss.critic_network.head_keys[0])).squeeze(-1)
            kappa = est.premium(pairs.clone(), network=critic).squeeze(-1)
            nxt = td["next", "observation"][:, :2]
            d = torch.hypot(nxt[:, 0] - cx, nxt[:, 1] - cy)
            inside, far = d < r, d >= r + 1.0
            # 0.25 m or more inside the edge: the head's resolution at Fourier scale 4 per
            # unit, so that an edge the classifier blurs does not stand for the interior
            deep = d < r - 0.25
            rew = td["next", "reward"].abs().mean()
            row = {
                "pairs": int(td.numel()),
                "inside_pairs": int(inside.sum()),
                "p_inside_mean": float(p_hat[inside].mean()) if inside.any() else None,
                "p_inside_ratio": float(p_hat[inside].mean() / ps) if inside.any() else None,
                "deep_pairs": int(deep.sum()),
                "p_deep_ratio": float(p_hat[deep].mean() / ps) if deep.any() else None,
                # the expected falls over all visited pairs, head against truth
                "fall_mass_ratio": (
                    float(p_hat.sum() / (ps * inside.sum())) if inside.any() else None
                ),
                "far_frac_ge_1e-3": float((p_hat[far] >= 1e-3).float().mean()),
                "far_p99": float(p_hat[far].quantile(0.99)),
                "far_p_mean": float(p_hat[far].mean()),
                "kappa_det_mean": float(kappa[~inside].abs().mean()),
                "kappa_inside_mean": float(kappa[inside].mean()) if inside.any() else None,
                "abs_reward_mean": float(rew),
                "kappa_det_over_reward": float(kappa[~inside].abs().mean() / rew),
            }
            out[mode] = {k: (round(v, 6) if isinstance(v, float) else v) for k, v in row.items()}
    env.close()
    # the hazard itself, wherever the policy goes: a robot at (x, y) moving +x at 1.5 m/s
    # with action (1, 0), on lines y = 0 (through the disc) and y = -2.0, -2.5 (1 m and more
    # outside it)
    rows = []
    for yv in (0.0, -(r + 1.0), -(r + 1.5)):
        xs = torch.linspace(cx - 3.0, cx + 3.0, 61)
        n = len(xs)
        gx, gy = (float(v) for v in base.goal)
        obs = torch.stack(
            [
                xs,
                torch.full((n,), yv),
                torch.full((n,), 1.5),
                torch.zeros(n),
                gx - xs,
                torch.full((n,), gy - yv),
                torch.ones(n),
                torch.zeros(n),
            ],
            -1,
        )
        pairs = TensorDict(
            {"observation": obs, "action": torch.tensor([[1.0, 0.0]]).expand(n, 2)}, [n]
        )
        with torch.no_grad():
            h = critic.head(pairs)
        p_hat = torch.sigmoid(h.get(loss.critic_network.head_keys[0])).squeeze(-1)
        nx = xs + 1.5 * float(base.dt)
        d = torch.hypot(nx - cx, torch.full_like(nx, yv) - cy)
        rows.append((p_hat, d))
    p0, d0 = rows[0]
    far = torch.cat([p for p, d in rows[1:]])
    out["line"] = {
        "p_inside_ratio": round(float(p0[d0 < r].mean() / ps), 4),
        "p_inside_min_ratio": round(float(p0[d0 < r].min() / ps), 4),
        "far_max": round(float(far.max()), 6),
    }
    return out


def table(runs: Path, variants: set[str] | None = None) -> str:
    """The markdown table of the runs in ``runs`` (one line per run, in file order; only
    ``variants`` when given)."""
    head = (
        "| variant | alpha | seed | fall | success | p_hat inside / slip_prob | share >= 1e-3, 1 m+ out "
        "| mean abs kappa on p = 0 pairs / mean abs r | kappa inside | inside pairs (det.) | train s |"
    )
    lines = [head, "|" + "---|" * 11]
    for line in runs.read_text().splitlines():
        r = json.loads(line)
        if variants and r["variant"] not in variants:
            continue
        p = r["probe"].get("stoch") or {}
        det = r["probe"].get("det") or {}

        def f(v, fmt):
            return "-" if v is None else format(v, fmt)

        lines.append(
            f"| {r['variant']} | {r['alpha']:g} | {r['seed']} | {r['fall_rate']:.3f} | "
            f"{r['success_rate']:.3f} | {f(p.get('p_inside_ratio'), '.2f')} | "
            f"{f(p.get('far_frac_ge_1e-3'), '.4f')} | {f(p.get('kappa_det_over_reward'), '.4f')} | "
            f"{f(p.get('kappa_inside_mean'), '.3f')} | {det.get('inside_pairs', '-')} | "
            f"{r['train_s']:.0f} |"
        )
    return "\n".join(lines)


def seed_table(runs: Path, variants: list[str], alpha: float = 0.1, frames: int = 491520) -> str:
    """Markdown: one row per training seed, one column per variant (its fall rate, and its
    success where below 0.9), then the mean fall, the seeds that detour (fall <= 0.0134: at most 4 of 300 episodes) and those
    with success >= 0.9, each over the seeds that variant ran. ``firl`` rows of seeds the recipe
    variant lacks count as the recipe's (``rff4_w10_ent03`` and ``firl`` are one recipe)."""
    got: dict[str, dict[int, dict]] = {v: {} for v in variants}
    for line in runs.read_text().splitlines():
        r = json.loads(line)
        if (
            r["alpha"] != alpha
            or r["frames"] != frames
            or r["task"] != "DirectionalTerrain-contour"
        ):
            continue
        if r["variant"] in got:
            got[r["variant"]][r["seed"]] = r
    if "rff4_w10_ent03" in got:
        for line in runs.read_text().splitlines():
            r = json.loads(line)
            if (r["variant"], r["alpha"], r["frames"]) == ("firl", alpha, frames):
                got["rff4_w10_ent03"].setdefault(r["seed"], r)
    seeds = sorted({s for v in got.values() for s in v})
    lines = ["| seed | " + " | ".join(variants) + " |", "|---|" + "---|" * len(variants)]
    for s in seeds:
        cells = []
        for v in variants:
            r = got[v].get(s)
            if r is None:
                cells.append("")
            else:
                low = f" (success {r['success_rate']:.2f})" if r["success_rate"] < 0.9 else ""
                cells.append(f"{r['fall_rate']:.3f}{low}")
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    for name, fn in (
        ("mean fall", lambda rs: f"{sum(r['fall_rate'] for r in rs) / len(rs):.3f}"),
        (
            "seeds that detour (at most 4 of 300 episodes fall)",
            lambda rs: f"{sum(r['fall_rate'] <= 0.0134 for r in rs)} of {len(rs)}",
        ),
        (
            "seeds with success >= 0.9",
            lambda rs: f"{sum(r['success_rate'] >= 0.9 for r in rs)} of {len(rs)}",
        ),
    ):
        lines.append(
            f"| {name} | "
            + " | ".join(fn(list(got[v].values())) if got[v] else "" for v in variants)
            + " |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--variant", help=f"one of {sorted(VARIANTS)}, oracle_after<N> or st15_oracle (controls)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--alpha", type=float, default=0.1)
    ap.add_argument("--frames", type=int, default=491520)
    ap.add_argument("--task", default="DirectionalTerrain-contour")
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", default=str(ROOT / "results" / "premium-head"))
    ap.add_argument(
        "--table",
        nargs="?",
        const="",
        help="print the table of --out's runs (comma-separated variants: only those) and stop",
    )
    ap.add_argument(
        "--seed-table",
        help="print the per-seed fall rates of these comma-separated variants (--alpha) and stop",
    )
    ap.add_argument(
        "--reprobe",
        action="store_true",
        help="probe the finished run of --variant/--seed/--alpha/--frames again and print it "
        "(a probe field added later; nothing is trained or written)",
    )
    a = ap.parse_args()
    if a.seed_table:
        print(seed_table(Path(a.out) / "runs.jsonl", a.seed_table.split(","), a.alpha))
        return
    if a.table is not None:
        print(table(Path(a.out) / "runs.jsonl", set(filter(None, a.table.split(",")))))
        return
    run_dir = f"{a.out}/{a.task}/{a.variant}-a{a.alpha}-f{a.frames}/seed{a.seed}"
    if a.reprobe:
        print(json.dumps({"variant": a.variant, "seed": a.seed, "probe": probe(run_dir, a.seed)}))
        return
    t0 = time.time()
    cfg = recipe(a.variant, a.seed, a.alpha, a.frames, a.task, run_dir)
    start_noise = graph.train_env_kwargs(cfg).get("start_noise", 0.25)  # (the env's default)
    train(cfg)
    train_s = time.time() - t0
    res = evaluate_checkpoint(run_dir, episodes=a.episodes, seeds=(10000 + a.seed,))[
        "deterministic"
    ]
    row = {
        "variant": a.variant,
        "task": a.task,
        "alpha": a.alpha,
        "frames": a.frames,
        "seed": a.seed,
        "train_s": round(train_s, 1),
        "train_start_noise": float(start_noise),
        **{k: round(float(res[k][0]), 4) for k in ("success_rate", "fall_rate", "cvar_cost")},
        "probe": probe(run_dir, a.seed),
    }
    Path(a.out).mkdir(parents=True, exist_ok=True)
    with open(Path(a.out) / "runs.jsonl", "a") as f:
        f.write(json.dumps(row) + "\n")
    print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
