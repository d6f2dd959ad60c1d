"""FiRL against PPO+Finsler on DirectionalTerrain-contour, trained for real.

On the contour layout the goal lies on the start's contour line and a slip disc (a fall with
probability 0.01 per step inside it) sits on the straight line. The exact lattice optima
(docs/contour_exact.md, ``studies/contour_alpha.py``) say the mean optimum crosses the disc
(P(fall) 0.182) and the nested CVaR_0.1 optimum detours round it (P(fall) 0, a margin of 1.06
in nested value over the crossing). Both methods train on the task's recipe (starts spread
+-1.5 m per axis for every method, ``task.train_env_kwargs``; evaluation on the task's +-0.25 m)
at 4x the demo budget (491,520 frames), FiRL at its recipe's alpha 0.1, and are evaluated on
300 deterministic episodes per seed.

A trained outcome differs from CPU to CPU, so the assertions are over seeds, with the margin
the measured spread supports (docs/risk_measurements.md, "The risk level you set is the risk you get",
this machine, 2026-12-24, ``studies/premium_head.py`` with the same recipe):

- FiRL: 15 of 15 seeds (0-14) detour, falls 0.000-0.007 and success 0.99-1.00. Asserted: fall
  <= 0.03 and success >= 0.9 on at least 1 of the 2 seeds.
- PPO+Finsler: 10 of 10 seeds (0-9) cross, falls 0.107-0.157 (on the old +-0.25 m starts 10 of 10,
  0.100-0.183). Asserted: fall >= 0.05 on both seeds (at a per-seed rate of 0.10 a seed falls
  15 times or fewer in 300 episodes with probability about 0.002).

About 2-3 minutes of wall time on 2 cores (four runs, two jobs; not a speed figure).
"""

from __future__ import annotations

import pytest
import torch

from firl_torchrl.recipes.compare import compare
from firl_torchrl.recipes.demo import PRESET

SEEDS = (0, 1)
FRAMES = 491_520  # 4x the demo's per-run budget


@pytest.mark.slow  # about 3 minutes; in the default run (CI runs it)
def test_firl_goes_round_the_slip_disc_where_ppo_finsler_crosses_it(tmp_path):
    torch.set_num_threads(1)
    res = compare(
        task="DirectionalTerrain-contour",
        methods=["firl", "ppo_finsler"],
        seeds=list(SEEDS),
        episodes=300,
        out_dir=tmp_path,
        overrides=[
            *[p for p in PRESET if not p.startswith("collector.total_frames")],
            f"collector.total_frames={FRAMES}",
        ],
        jobs=2,
        figures=False,
        progress=False,
    )
    got = {(r["method"], int(r["seed"])): r for r in res.per_seed}
    firl = [got["firl", s] for s in SEEDS]
    pf = [got["ppo_finsler", s] for s in SEEDS]
    round_it = [r["fall_rate"] <= 0.03 and r["success_rate"] >= 0.9 for r in firl]
    # the seed spread behind each bound: the module docstring
    assert sum(round_it) >= 1, [(r["fall_rate"], r["success_rate"]) for r in firl]
    assert all(r["fall_rate"] >= 0.05 for r in pf), [r["fall_rate"] for r in pf]
