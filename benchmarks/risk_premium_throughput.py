"""Training frames/s of the risk-premium learner against ppo_finsler and firl (one-step).

``python benchmarks/risk_premium_throughput.py [iterations] [rounds]`` on DirectionalTerrain:
``method=ppo_finsler``, ``method=firl`` (the one-step nested estimator, the recipe default)
and ``method=firl`` with its critic, loss and value estimator swapped for the risk-premium
learner (:func:`premium_method`: ``critic=premium``, ``RiskPremiumLoss`` with a target
critic, ``RiskPremiumGAE``). Each round runs each arm for ``iterations`` iterations of 2048
frames, alternating the order; the fps of an arm is the median over its iterations after the
first. Timings are only comparable as ratios within one run.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile

from omegaconf import DictConfig, OmegaConf

from firl_torchrl.recipes.config import compose
from firl_torchrl.recipes.train import train


def premium_method(cfg: DictConfig, alpha: float = 0.1) -> DictConfig:
    """``cfg`` (a composed ``method=firl`` recipe) with the risk-premium learner's nodes."""
    OmegaConf.set_struct(cfg, False)
    m, ppo = cfg.method, cfg.ppo
    m.critic = "premium"
    m.loss = OmegaConf.create(
        {
            "_target_": "firl_torchrl.objectives.RiskPremiumLoss",
            "alpha": alpha,
            "delay_value": True,
            "clip_epsilon": ppo.clip_epsilon,
            "entropy_coeff": ppo.entropy_coeff,
            "critic_coeff": ppo.critic_coeff,
            "normalize_advantage": ppo.normalize_advantage,
            "loss_critic_type": "l2",
        }
    )
    m.value = OmegaConf.create(
        {
            "_target_": "firl_torchrl.objectives.RiskPremiumGAE",
            "gamma": ppo.gamma,
            "lmbda": ppo.lmbda,
            "alpha": alpha,
        }
    )
    return cfg


def _cfg(name: str, iterations: int, run_dir: str) -> DictConfig:
    base = "ppo_finsler" if name == "ppo_finsler" else "firl"
    cfg = compose(
        [
            f"method={base}",
            "task=DirectionalTerrain",
            f"collector.total_frames={2048 * iterations}",
            "progress=false",
            f"run_dir={run_dir}/{name}",
        ]
    )
    return premium_method(cfg) if name == "firl_premium" else cfg


def main(iterations: int = 3, rounds: int = 2) -> None:
    arms = ("ppo_finsler", "firl_premium", "firl")
    fps = {a: [] for a in arms}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            for name in arms if r % 2 == 0 else arms[::-1]:
                hist = train(_cfg(name, iterations, f"{tmp}/{r}")).history
                fps[name].append(statistics.median(h["fps"] for h in hist[1:]))
                print(r, name, round(fps[name][-1], 1), flush=True)
    ratio = {a: [x / y for x, y in zip(fps[a], fps["ppo_finsler"])] for a in arms[1:]}
    print(
        "RESULT "
        + json.dumps(
            {
                "fps_median": {a: statistics.median(v) for a, v in fps.items()},
                "ratio_to_ppo_finsler_per_round": ratio,
            }
        )
    )


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
