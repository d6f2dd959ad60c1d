"""firl_torchrl.envs: the task suite (see shared/DESIGN.md and docs/tasks.md).

:func:`make_env` builds a task, :func:`list_tasks` lists them and :func:`register_task` adds
one (``firl_torchrl.envs.registry``).
"""

from firl_torchrl.envs.progress import TaskProgress
from firl_torchrl.envs.registry import (
    TASK_DISTANCE,
    TASK_FALL,
    TASK_START,
    TASK_SUCCESS,
    list_tasks,
    make_env,
    register_task,
    task_info,
    unregister_task,
)
from firl_torchrl.envs.task import TaskFinish

__all__ = [
    "TASK_DISTANCE",
    "TASK_FALL",
    "TASK_START",
    "TASK_SUCCESS",
    "TaskFinish",
    "TaskProgress",
    "list_tasks",
    "make_env",
    "register_task",
    "task_info",
    "unregister_task",
]
