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


# ------------------------------------------------------------ a task from the user's own module
PLUGIN = '''
"""A user's tasks: DirectionalTerrain-contour with the goal 10 m away."""
import functools

from firl_torchrl.envs import directional, register_task, task_info

register_task(
    "{task_id}",
    functools.partial(directional.build_one, goal=(10.0, 0.0)),
    overrides=task_info("DirectionalTerrain-contour")["overrides"],
    batches_itself=True,
    description="DirectionalTerrain-contour with the goal 10 m away",
    recipe={{"num_envs": 8}},
)
'''


def _firl(args, pythonpath, cwd):
    """``firl <args>`` in a fresh process (the console script's ``main``), with ``pythonpath``."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    env.pop("RL_LOGGING_LEVEL", None)
    env.pop("FIRL_TASK_MODULES", None)
    code = "import sys; from firl_torchrl.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=300,
    )


def test_a_task_from_a_module_trains_evaluates_and_resumes_with_the_firl_command(tmp_path):
    """``firl --import mytasks train task=<its task>`` in a fresh process; the run's config
    records the module, so ``firl evaluate`` and ``resume=`` in other fresh processes (no
    ``--import``) find the task. The commands are quiet: no warning, no TorchRL log line, no
    ``nan`` in the progress bar."""
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "mytasks_newcomer.py").write_text(PLUGIN.format(task_id="MyGoal-newcomer"))
    run = tmp_path / "run"
    tiny = [a for a in TINY if a != "progress=false"]
    train = ["train", "task=MyGoal-newcomer", "method=ppo", f"run_dir={run}", "max_iterations=2"]
    done = _firl(["--import", "mytasks_newcomer", *train, *tiny], lib, tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "iterations: 2  frames: 128" in done.stdout
    for noise in ("Warning", "[torchrl]", "nan"):
        assert noise not in done.stderr, (noise, done.stderr[-2000:])
    assert OmegaConf.load(run / "config.yaml").imports == ["mytasks_newcomer"]

    done = _firl(["evaluate", f"checkpoint={run}", "episodes=4"], lib, tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.splitlines()[-1].startswith("deterministic: success")
    done = _firl(["train", f"resume={run}", "max_iterations=3"], lib, tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "iterations: 3  frames: 192" in done.stdout


def test_an_installed_package_adds_tasks_through_the_entry_point_group(tmp_path):
    """A distribution declaring ``[firl_torchrl.tasks] mine = mytasks_ep`` (here a bare
    ``.dist-info`` on PYTHONPATH): ``firl list`` and ``make_env`` see its task, no ``--import``."""
    import subprocess
    import sys

    lib = tmp_path / "lib"
    info = lib / "mytasks_ep-0.1.dist-info"
    info.mkdir(parents=True)
    (lib / "mytasks_ep.py").write_text(PLUGIN.format(task_id="MyGoal-entrypoint"))
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: mytasks-ep\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[firl_torchrl.tasks]\nmine = mytasks_ep\n")
    done = _firl(["list"], lib, tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "MyGoal-entrypoint" in done.stdout
    code = (
        "from firl_torchrl.envs import make_env, task_info; "
        "env = make_env('MyGoal-entrypoint', num_envs=2); "
        "print(env.goal, task_info('MyGoal-entrypoint')['module'])"
    )
    import os

    env = {**os.environ, "PYTHONPATH": str(lib)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["(10.0,", "0.0)", "mytasks_ep"]


@pytest.mark.slow
def test_the_readme_quickstart_runs_as_written_from_an_empty_shell(tmp_path):
    """The README's quickstart block, verbatim, in ``bash -e`` with a clean environment (only
    PATH and HOME), from a folder holding the venv: both commands exit 0, the figure is there."""
    import re
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text(encoding="utf-8")
    block = re.search(r"## Quickstart.*?```bash\n(.*?)```", readme, flags=re.DOTALL).group(1)
    (tmp_path / ".venv").symlink_to(root / ".venv")
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    done = subprocess.run(
        ["bash", "-e", "-c", block],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "results" / "quickstart" / "trajectories.png").stat().st_size > 0
    assert "deterministic: success" in done.stdout and "stochastic: success" in done.stdout
    for noise in ("Traceback", "Warning", "[torchrl]"):
        assert noise not in done.stderr, (noise, done.stderr[-3000:])
