"""firl_torchrl.recipes: the training graph, hydra recipes and the training loop.

``compose(overrides)`` builds a validated config from the YAML recipes in ``recipes/``
(shipped in the wheel as ``firl_torchrl/recipes/conf``), ``train(cfg)`` runs it, and
``compare(...)`` / ``sweep_slope(...)`` train and evaluate several methods (see
docs/recipes.md).
"""

from firl_torchrl.recipes.config import CONF_DIR, RecipeError, compose, register_configs
from firl_torchrl.recipes.train import NonFiniteLossError, TrainResult, train

__all__ = [
    "CONF_DIR",
    "NonFiniteLossError",
    "RecipeError",
    "TrainResult",
    "compose",
    "register_configs",
    "train",
]
