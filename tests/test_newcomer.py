"""A newcomer's path: register a task in a few lines, then ``firl train task=<it> method=ppo``."""

from __future__ import annotations

import functools

import pytest
from omegaconf import OmegaConf

from conftest import TINY
from firl_torchrl.cli import main
from firl_torchrl.envs import directional, list_tasks, register_task, task_info, unregister_task


@pytest.fixture
def far_goal():
    """DirectionalTerrain-contour with the goal 10 m away, registered for one test."""
    register_task(
        "DirectionalTerrain-newcomer",
        functools.partial(directional.build_one, goal=(10.0, 0.0)),
        overrides=task_info("DirectionalTerrain-contour")["overrides"],
        batches_itself=True,
        description="DirectionalTerrain-contour with the goal 10 m away",
        recipe={"num_envs": 8, "cvar_return_threshold": 4.0},
    )
    yield "DirectionalTerrain-newcomer"
    unregister_task("DirectionalTerrain-newcomer")


def test_registered_task_trains_one_iteration_without_a_yaml(far_goal, tmp_path):
    assert far_goal in list_tasks()
    run = tmp_path / "run"
    args = ["train", f"task={far_goal}", "method=ppo", f"run_dir={run}", "max_iterations=1"]
    assert main([*args, *TINY]) == 0
    cfg = OmegaConf.load(next(run.rglob("config.yaml")))
    assert cfg.task.id == far_goal and cfg.task.cvar_return_threshold == 4.0


def test_unregistered_task_choice_still_names_the_valid_ones(capsys):
    assert main(["train", "task=DirectionalTerrain-nowhere", "max_iterations=1"]) == 2
    assert "DirectionalTerrain-nowhere" in capsys.readouterr().err
