"""firl_torchrl.envs (see shared/DESIGN.md)."""

from firl_torchrl.envs.registry import (
    TASK_DISTANCE,
    TASK_FALL,
    TASK_START,
    TASK_SUCCESS,
    TaskProgress,
    list_tasks,
    make_env,
    task_info,
)

__all__ = [
    "TASK_DISTANCE",
    "TASK_FALL",
    "TASK_START",
    "TASK_SUCCESS",
    "TaskProgress",
    "list_tasks",
    "make_env",
    "task_info",
]
