"""PPO against PPO+Finsler on the seeds' terrain (``DirectionalTerrain``), trained for real.

Both methods train at the demo's per-run budget (``firl_torchrl.recipes.demo.PRESET``,
122,880 frames) on training seeds 0, 1 and 2, and their deterministic evaluation paths are
classified the lattice's way (:func:`~firl_torchrl.recipes.compare.classify_paths`: a path
that walks anywhere with friction use ``u >= 1`` crosses the slip region on the knoll's
flank). The exact optima (docs/terrain_exact.md) say the task-reward mean optimum (PPO's)
goes straight through the slip region and the shaped optimum (PPO+Finsler's) curves round
it, beating standing still by 20.4 (0.54 of the task optimum's margin); the test checks that
the trained agents do the same, and that PPO+Finsler's paths avoid the region while reaching
the goal (standing still also avoids it, so a learner that does not move fails).

A trained outcome differs from CPU to CPU (other float reductions, other weights), so every
assertion is over seeds ("k of 3"), with the margin the ten-seed spread supports
(docs/stuck_seeds.md, training seeds 0-9 at this budget on one machine): SPREAD below. FiRL
is not asserted here: its learner stands still on some seeds (docs/stuck_seeds.md).

About 2-4 minutes on 2 cores (six runs, two jobs).
"""

from __future__ import annotations

import pytest
import torch

from firl_torchrl.recipes.compare import (
    EVAL_SEED_OFFSET,
    classify_paths,
    compare,
    load_actor,
    rollout_paths,
    task_terrain,
)
from firl_torchrl.recipes.demo import PRESET

SEEDS = (0, 1, 2)
PATHS = 100


def _classify(run_dir, seed: int) -> dict[str, float]:
    """Shares of the run's deterministic paths entering the slip region / reaching the goal."""
    actor, cfg = load_actor(run_dir)
    paths = rollout_paths(actor, cfg, episodes=PATHS, max_steps=600, seed=seed)
    counts = classify_paths(paths, task_terrain(cfg))
    return {k: counts[k] / counts["paths"] for k in ("slip_paths", "goal_paths")}


@pytest.mark.slow  # about 2-4 minutes; in the default run (CI runs it)
def test_ppo_climbs_through_the_slip_region_and_ppo_finsler_goes_round_it(tmp_path):
    torch.set_num_threads(1)
    res = compare(
        task="DirectionalTerrain",
        methods=["ppo", "ppo_finsler"],
        seeds=list(SEEDS),
        episodes=200,
        out_dir=tmp_path,
        overrides=list(PRESET),
        jobs=2,
        figures=False,
        progress=False,
    )
    shares = {
        (m, s): _classify(tmp_path / "runs" / f"{m}-seed{s}", EVAL_SEED_OFFSET + s)
        for m in ("ppo", "ppo_finsler")
        for s in SEEDS
    }
    direct = [shares["ppo", s]["slip_paths"] >= 0.5 for s in SEEDS]
    round_it = [
        shares["ppo_finsler", s]["goal_paths"] >= 0.5
        and shares["ppo_finsler", s]["slip_paths"] <= 0.1
        for s in SEEDS
    ]
    # SPREAD: see the module docstring
    assert sum(direct) >= 2, shares
    assert sum(round_it) >= 2, shares
    # the evaluation agrees: pooled over the seeds, PPO+Finsler's tail cost is below PPO's
    rows = {r["method"]: r for r in res.rows}
    assert rows["ppo_finsler"]["cvar_cost_ci_high"] < rows["ppo"]["cvar_cost_ci_low"]
