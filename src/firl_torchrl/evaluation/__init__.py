"""firl_torchrl.evaluation (see shared/DESIGN.md)."""

from firl_torchrl.evaluation.evaluate import evaluate, prepare_env, run_episodes
from firl_torchrl.evaluation.intervals import (
    bootstrap_cvar_interval,
    episode_intervals,
    wilson_interval,
)
from firl_torchrl.evaluation.metrics import energy_per_metre, episode_cost, summarize_episodes
from firl_torchrl.evaluation.tables import comparison_table, to_csv, to_markdown

__all__ = [
    "bootstrap_cvar_interval",
    "comparison_table",
    "energy_per_metre",
    "episode_cost",
    "episode_intervals",
    "evaluate",
    "prepare_env",
    "run_episodes",
    "summarize_episodes",
    "to_csv",
    "to_markdown",
    "wilson_interval",
]
