"""One task contract: every task of ``list_tasks()`` writes the same keys (``firl_torchrl.keys``)
with the same shapes and dtypes, and ``num_envs=None`` means batch ``[]`` for every task; the
registry's public ``register_task``; the envs modules import no registry (no circles)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import torch

from firl_torchrl import keys
from firl_torchrl.envs import (
    TaskFinish,
    directional,
    list_tasks,
    make_env,
    register_task,
    task_info,
    unregister_task,
)

ENVS = Path(__file__).resolve().parents[1] / "src" / "firl_torchrl" / "envs"
#: (key, trailing shape or None for any, dtype)
CONTRACT = [
    ("observation", None, torch.float32),
    (keys.STEP_COUNT, (1,), torch.int64),
    (keys.TASK_DISTANCE, (1,), torch.float32),
    (keys.TASK_SUCCESS, (1,), torch.bool),
    (keys.TASK_FALL, (1,), torch.bool),
    (keys.ROOT_POS, (3,), torch.float32),
    *[(k, None, torch.float32) for k in keys.COST_KEYS + keys.EXTRA_KEYS if k != keys.ROOT_POS],
]


@pytest.mark.parametrize("num_envs", [None, 2])
@pytest.mark.parametrize("task", list_tasks())
def test_every_task_keeps_the_contract(task, num_envs):
    env = make_env(task, num_envs=num_envs, seed=0)
    batch = torch.Size([]) if num_envs is None else torch.Size([num_envs])
    try:
        assert env.batch_size == batch
        spec = env.observation_spec
        for key, shape, dtype in CONTRACT:
            assert spec[key].dtype == dtype, (key, spec[key].dtype)
            assert spec[key].shape[: len(batch)] == batch, key
            if shape is not None:
                assert spec[key].shape[len(batch) :] == shape, (key, spec[key].shape)
        td = env.rollout(3, break_when_any_done=False)
        nxt = td["next"]
        for key, _shape, dtype in CONTRACT:
            assert nxt[key].dtype == dtype, key
            assert nxt[key].shape[: len(batch) + 1] == (*batch, 3), (key, nxt[key].shape)
        assert (nxt[keys.STEP_COUNT] >= 1).all()
        assert not (nxt[keys.TASK_SUCCESS] & nxt[keys.TASK_FALL]).any()
        assert torch.isfinite(nxt[keys.TASK_DISTANCE]).all()
    finally:
        env.close()


def test_directional_distance_is_progress_toward_the_goal():
    # calm, flat, the goal straight ahead along +y: distance = y travelled since the reset
    env = make_env(
        "DirectionalTerrain-contour", slope_deg=0.0, steep_deg=0.0, wind=0.0, gust_std=0.0,
        start=(0.0, 0.0), goal=(0.0, 5.0), start_noise=0.0, slip_prob=0.0, seed=0,
    )  # fmt: skip
    td = env.rollout(10, lambda td: td.set("action", torch.tensor([0.0, 1.0])))
    pos = td["next", keys.ROOT_POS]
    torch.testing.assert_close(td["next", keys.TASK_DISTANCE][..., 0], pos[..., 1])
    assert (td["next", keys.TASK_DISTANCE][1:] > td["next", keys.TASK_DISTANCE][:-1]).all()


def test_no_envs_module_imports_the_registry():
    """The families import firl_torchrl.envs.task, never the registry (no import circle)."""
    modules = {p.stem for p in ENVS.glob("*.py")}
    for path in ENVS.glob("*.py"):
        if path.stem in ("registry", "render", "__init__"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                names = {a.name for a in node.names}
                assert node.module not in ("firl_torchrl.envs.registry", "firl_torchrl.envs.render")
                if node.module == "firl_torchrl.envs":  # only submodules, never make_env & co
                    assert names <= modules, (path.name, names - modules)
            elif isinstance(node, ast.Import):
                assert not any(a.name.startswith("firl_torchrl.envs.registry") for a in node.names)


class _Ticker(directional.DirectionalTerrain):
    pass


def test_register_task_function_decorator_and_errors():
    @register_task("Ticker-v0", batches_itself=True, description="a DirectionalTerrain subclass")
    def ticker(num_envs=None, seed=None, horizon=5):
        env = _Ticker(num_envs=num_envs, seed=seed, horizon=horizon)
        return env, TaskFinish(forward=(1.0, 0.0, 0.0))

    try:
        assert "Ticker-v0" in list_tasks()
        assert task_info("Ticker-v0")["overrides"] == ["num_envs", "seed", "horizon"]
        env = make_env("Ticker-v0", num_envs=3, seed=0)
        td = env.rollout(7, break_when_any_done=False)
        assert td["next", keys.STEP_COUNT].max() == 5  # the env's own horizon
        with pytest.raises(ValueError, match=r"unknown override\(s\) \['horizn'\].*horizon"):
            make_env("Ticker-v0", horizn=3)
        with pytest.raises(ValueError, match="num_envs=0"):
            make_env("Ticker-v0", num_envs=0)
        with pytest.raises(ValueError, match="already a task"):
            register_task("Ticker-v0", ticker)
        with pytest.raises(ValueError, match="unknown task_id 'Ticker-v1'.*Ticker-v0"):
            make_env("Ticker-v1")
    finally:
        unregister_task("Ticker-v0")
    assert "Ticker-v0" not in list_tasks()
    with pytest.raises(ValueError, match="exactly one of task_id or pattern"):
        register_task(build_one=ticker)
    with pytest.raises(ValueError, match="overrides="):
        register_task("Kw-v0", lambda **kw: None)
    with pytest.raises(ValueError, match="no registered task family 'Ticker-v0'"):
        unregister_task("Ticker-v0")


def test_a_worker_family_is_fanned_out_with_serial_workers():
    """A family that does not batch itself gets a SerialEnv of finished, seeded workers."""
    seeds = []

    def one(seed=None):
        seeds.append(seed)
        return directional.build_one(num_envs=None, seed=seed)

    register_task("OneRobot-v0", one, description="one robot per env")
    try:
        env = make_env("OneRobot-v0", num_envs=2, seed=10)
        assert type(env).__name__ == "SerialEnv" and env.batch_size == torch.Size([2])
        assert env.rollout(2)["next", keys.TASK_DISTANCE].shape == (2, 2, 1)
        assert {10, 11} <= set(seeds)
        env.close()
    finally:
        unregister_task("OneRobot-v0")


def test_directional_keeps_its_own_success_and_fall():
    """TaskProgress(target_distance=None) adds the distance and leaves the env's flags alone."""
    env = make_env(
        "DirectionalTerrain-contour", num_envs=2, seed=0, start=(7.7, 0.0), start_noise=0.0
    )
    td = env.rollout(20, lambda td: td.set("action", torch.tensor([[1.0, 0.0]] * 2)))
    assert td["next", keys.TASK_SUCCESS][:, -1].all()  # the goal disc (r = 0.4) is reached
    assert (td["next", keys.TASK_DISTANCE][:, -1] < 0.4).all()  # far short of any target
