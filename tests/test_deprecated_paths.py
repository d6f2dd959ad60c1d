"""Old import paths of moved names keep working for one release, with a DeprecationWarning
that names the new path, and return the very same objects."""

from __future__ import annotations

import importlib

import pytest

OLD_PATHS = [
    ("firl_torchrl.envs.tabular", "TabularMDP", "firl_torchrl.exact"),
    ("firl_torchrl.envs.tabular", "three_state_example", "firl_torchrl.exact"),
    ("firl_torchrl.envs.tabular", "corridor", "firl_torchrl.exact"),
    ("firl_torchrl.envs.tabular", "lattice_fall_mdp", "firl_torchrl.exact"),
    ("firl_torchrl.envs.tabular", "lattice_goal_and_start", "firl_torchrl.exact"),
    ("firl_torchrl.risk", "CVaRBellmanOperator", "firl_torchrl.exact"),
    ("firl_torchrl.risk", "ValueIterationResult", "firl_torchrl.exact"),
    ("firl_torchrl.risk", "value_iteration", "firl_torchrl.exact"),
    ("firl_torchrl.risk", "premium_policy_iteration", "firl_torchrl.exact"),
    ("firl_torchrl.risk", "tabular_kappa", "firl_torchrl.exact"),
    ("firl_torchrl.risk.tabular", "CVaRBellmanOperator", "firl_torchrl.exact.bellman"),
    ("firl_torchrl.risk.tabular", "ValueIterationResult", "firl_torchrl.exact.bellman"),
    ("firl_torchrl.risk.tabular", "value_iteration", "firl_torchrl.exact.bellman"),
    ("firl_torchrl.risk.premium", "tabular_kappa", "firl_torchrl.exact.premium"),
    ("firl_torchrl.risk.premium", "tabular_one_step", "firl_torchrl.exact.premium"),
    ("firl_torchrl.risk.premium", "premium_policy_evaluation", "firl_torchrl.exact.premium"),
    ("firl_torchrl.risk.premium", "premium_policy_iteration", "firl_torchrl.exact.premium"),
    ("firl_torchrl.envs.terrain_lattice", "TerrainLayout", "firl_torchrl.exact.terrain_lattice"),
    ("firl_torchrl.envs.terrain_lattice", "terrain_lattice", "firl_torchrl.exact.terrain_lattice"),
    ("firl_torchrl.envs.terrain_lattice", "solve_terrain", "firl_torchrl.exact.terrain_lattice"),
    ("firl_torchrl.envs.terrain_lattice", "OBJECTIVES", "firl_torchrl.exact.terrain_lattice"),
    (
        "firl_torchrl.envs.directional_lattice",
        "directional_lattice",
        "firl_torchrl.exact.directional_lattice",
    ),
    (
        "firl_torchrl.envs.directional_lattice",
        "CONTOUR_FINSLER",
        "firl_torchrl.exact.directional_lattice",
    ),
    ("firl_torchrl.objectives.nested", "NestedCVaR", "firl_torchrl.objectives.value"),
    ("firl_torchrl.recipes.graph", "FallCost", "firl_torchrl.transforms"),
    ("firl_torchrl.recipes.graph", "save_checkpoint", "firl_torchrl.recipes.checkpoint"),
    ("firl_torchrl.recipes.graph", "load_checkpoint", "firl_torchrl.recipes.checkpoint"),
    ("firl_torchrl.recipes.graph", "load_resume_checkpoint", "firl_torchrl.recipes.checkpoint"),
    ("firl_torchrl.recipes.graph", "CHECKPOINT", "firl_torchrl.recipes.checkpoint"),
    ("firl_torchrl.recipes.graph", "seed_everything", "firl_torchrl.recipes.checkpoint"),
    ("firl_torchrl.recipes.graph", "rng_state", "firl_torchrl.recipes.checkpoint"),
    ("firl_torchrl.recipes.graph", "set_rng_state", "firl_torchrl.recipes.checkpoint"),
    ("firl_torchrl.recipes.train", "resolve_run_dir", "firl_torchrl.recipes.checkpoint"),
    ("firl_torchrl.recipes.train", "resolve_speed", "firl_torchrl.recipes.speed"),
    ("firl_torchrl.recipes.train", "auto_workers", "firl_torchrl.recipes.speed"),
    ("firl_torchrl.recipes.train", "check_compile", "firl_torchrl.recipes.speed"),
    ("firl_torchrl.recipes.train", "compile_loss", "firl_torchrl.recipes.speed"),
    ("firl_torchrl.recipes.train", "loss_and_total", "firl_torchrl.recipes.speed"),
    ("firl_torchrl.recipes.train", "AUTO_MIN_ITERATIONS", "firl_torchrl.recipes.speed"),
    ("firl_torchrl.recipes.train", "COMPILE_NOTE", "firl_torchrl.recipes.speed"),
]


@pytest.mark.parametrize(("old", "name", "new"), OLD_PATHS, ids=lambda v: str(v))
def test_old_path_warns_and_returns_the_same_object(old, name, new):
    module = importlib.import_module(old)
    with pytest.warns(DeprecationWarning, match=f"{new}.{name}") as record:
        obj = getattr(module, name)
    assert obj is getattr(importlib.import_module(new), name)
    assert f"{old}.{name}" in str(record[0].message)
    assert record[0].filename == __file__  # the warning points at the caller's line


def test_from_import_of_an_old_path_warns():
    with pytest.warns(DeprecationWarning, match="firl_torchrl.exact.TabularMDP"):
        from firl_torchrl.envs.tabular import TabularMDP  # noqa: F401


@pytest.mark.parametrize(
    ("old", "name"),
    [("firl_torchrl.envs.tabular", "nope"), ("firl_torchrl.envs.terrain_lattice", "_private")],
)
def test_unknown_names_still_raise_attribute_error(old, name):
    with pytest.raises(AttributeError, match=name):
        getattr(importlib.import_module(old), name)


def test_names_that_stayed_do_not_warn(recwarn):
    from firl_torchrl.envs.tabular import TABULAR_STATE, TabularEnv  # noqa: F401
    from firl_torchrl.risk import cvar, two_point_kappa  # noqa: F401

    assert not [w for w in recwarn if issubclass(w.category, DeprecationWarning)]


RENAMED = [
    ("firl_torchrl.objectives", "RiskPremiumLoss", "firl_torchrl.objectives.FiRLLoss"),
    (
        "firl_torchrl.objectives.premium",
        "RiskPremiumLoss",
        "firl_torchrl.objectives.premium.FiRLLoss",
    ),
    (
        "firl_torchrl.objectives.losses",
        "FiRLLoss",
        "firl_torchrl.objectives.losses.FiRLNestedLoss",
    ),
    (
        "firl_torchrl.recipes.config",
        "RiskPremiumLossConfig",
        "firl_torchrl.recipes.config.FiRLLossConfig",
    ),
]


@pytest.mark.parametrize(("old", "name", "new"), RENAMED, ids=lambda v: str(v))
def test_old_name_warns_and_returns_the_renamed_object(old, name, new):
    module = importlib.import_module(old)
    with pytest.warns(DeprecationWarning, match=f"was renamed {new}") as record:
        obj = getattr(module, name)
    home, _, new_name = new.rpartition(".")
    assert obj is getattr(importlib.import_module(home), new_name)
    assert f"{old}.{name}" in str(record[0].message)
    assert record[0].filename == __file__


def test_firl_loss_with_a_nested_critic_builds_the_nested_learner_with_a_warning():
    """``FiRLLoss`` was the one-step nested learner's name: for one release, ``FiRLLoss(...)``
    with a critic that is not a ``RiskPremiumCritic`` builds a ``FiRLNestedLoss`` and says so;
    with the premium critic it is the risk-premium learner, without a warning."""
    import warnings

    from firl_torchrl.modules import (
        make_categorical_actor,
        make_nested_cvar_critic,
        make_risk_premium_critic,
    )
    from firl_torchrl.objectives import FiRLLoss, FiRLNestedLoss

    actor = make_categorical_actor(2, in_features=3)
    with pytest.warns(DeprecationWarning, match="FiRLNestedLoss") as record:
        old = FiRLLoss(actor, make_nested_cvar_critic(4, in_features=3), alpha=0.2, kappa=0.5)
    assert type(old) is FiRLNestedLoss and (old.alpha, old.kappa) == (0.2, 0.5)
    assert record[0].filename == __file__
    with pytest.warns(DeprecationWarning, match="FiRLNestedLoss"):  # the keyword call (hydra's)
        assert type(FiRLLoss(actor_network=actor, critic_network=old.critic_network)) is (
            FiRLNestedLoss
        )
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        new = FiRLLoss(actor, make_risk_premium_critic(in_features=3, num_actions=2))
    assert type(new) is FiRLLoss


def test_the_old_loss_group_name_still_composes():
    """``loss/firl`` (the nested learner's config before the rename) stays for one release."""
    from hydra.core.config_store import ConfigStore

    from firl_torchrl.recipes.config import FiRLNestedLossConfig, register_configs

    register_configs()
    repo = ConfigStore.instance().repo["loss"]
    assert repo["firl.yaml"].node._target_ == repo["firl_nested.yaml"].node._target_
    assert repo["firl_nested.yaml"].node._target_ == FiRLNestedLossConfig._target_
