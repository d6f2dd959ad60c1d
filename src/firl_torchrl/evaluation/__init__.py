"""firl_torchrl.evaluation (see shared/DESIGN.md)."""

from firl_torchrl.evaluation.evaluate import evaluate, prepare_env, run_episodes
from firl_torchrl.evaluation.metrics import energy_per_metre, episode_cost, summarize_episodes
from firl_torchrl.evaluation.tables import comparison_table, to_csv, to_markdown

__all__ = [
    "comparison_table",
    "energy_per_metre",
    "episode_cost",
    "evaluate",
    "prepare_env",
    "run_episodes",
    "summarize_episodes",
    "to_csv",
    "to_markdown",
]
