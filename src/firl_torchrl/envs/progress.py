r"""The per-step progress of a locomotion task: ``TaskProgress`` writes ``("task", "distance")``,
``("task", "fall")`` and ``("task", "success")`` (the keys of :mod:`firl_torchrl.keys`).

The task registry (:func:`firl_torchrl.envs.make_env`) puts it at the end of every task's
finishing step.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import Transform

from firl_torchrl import keys
from firl_torchrl.envs.task import check_distance
from firl_torchrl.keys import TASK_DISTANCE, TASK_FALL, TASK_START, TASK_SUCCESS

__all__ = ["TaskProgress"]


class TaskProgress(Transform):
    r"""Per-step progress of a locomotion task: distance along the slope, fall, success.

    ``distance = (root_pos - root_pos_at_reset) . forward`` with ``root_pos`` the
    ``("physics", "root_pos")`` entry of :class:`~firl_torchrl.transforms.MujocoKinematics`
    and ``forward`` the task's uphill along-slope unit vector (``(cos a, 0, sin a)`` for a
    slope ``a``); ``success = distance >= target_distance``; ``fall = terminated & ~success``
    (the task's unhealthy termination; tasks that never terminate never fall). An episode
    succeeds when ``success`` is set at some step and ``fall`` at none (the evaluation's
    definition, shared/DESIGN.md).

    The start position is carried in ``("task", "start_pos")`` (declared in the observation
    spec), so the transform is stateless and correct under partial resets and inside
    ``SerialEnv`` / ``ParallelEnv`` workers.

    Args:
        forward: ``[3]`` along-slope forward direction (normalised here).
        target_distance: success distance in metres (``> 0``), or ``None`` for an env that
            writes its own ``("task", "success")`` / ``("task", "fall")`` (then only the
            start and the distance are added).
        root_pos_key: where the root position is read.
        terminated_key: the termination entry.

    Examples:
        >>> from firl_torchrl.envs import make_env
        >>> env = make_env("SlopedHopper-12", seed=0)
        >>> td = env.rollout(5)
        >>> td["next", "task", "distance"].shape, td["next", "task", "success"].any().item()
        (torch.Size([5, 1]), False)
    """

    def __init__(
        self,
        forward: Any,
        target_distance: float | None,
        *,
        root_pos_key: Any = keys.ROOT_POS,
        terminated_key: Any = "terminated",
    ) -> None:
        fwd = torch.as_tensor(np.asarray(forward, dtype=np.float64)).reshape(-1)
        if fwd.shape != (3,) or not torch.isfinite(fwd).all() or fwd.norm() == 0:
            raise ValueError(f"forward must be a non-zero 3-vector, got forward={forward!r}")
        if target_distance is not None:
            target_distance = check_distance(target_distance)
        flags = [] if target_distance is None else [TASK_FALL, TASK_SUCCESS]
        super().__init__(
            in_keys=[root_pos_key, terminated_key],
            out_keys=[TASK_START, TASK_DISTANCE, *flags],
        )
        self.register_buffer("forward_dir", (fwd / fwd.norm()).to(torch.float32))
        self.target_distance = target_distance
        self.root_pos_key, self.terminated_key = root_pos_key, terminated_key

    def _progress(self, next_td: TensorDictBase, start: torch.Tensor) -> TensorDictBase:
        pos = next_td.get(self.root_pos_key)
        dist = ((pos - start) * self.forward_dir.to(pos)).sum(-1, keepdim=True)
        next_td.set(TASK_START, start)
        next_td.set(TASK_DISTANCE, dist)
        if self.target_distance is None:  # the env writes its own success / fall
            return next_td
        success = dist >= self.target_distance
        term = next_td.get(self.terminated_key, None)
        fall = torch.zeros_like(success) if term is None else term.bool() & ~success
        next_td.set(TASK_SUCCESS, success)
        next_td.set(TASK_FALL, fall)
        return next_td

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._progress(next_tensordict, tensordict.get(TASK_START))

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        start = tensordict_reset.get(self.root_pos_key).clone()
        return self._progress(tensordict_reset, start)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(
            "TaskProgress needs the reset-time root position of a live env; use it inside a "
            "TransformedEnv (make_env adds it)."
        )

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        b, dev = observation_spec.shape, observation_spec.device
        observation_spec[TASK_START] = Unbounded((*b, 3), dtype=torch.float32, device=dev)
        observation_spec[TASK_DISTANCE] = Unbounded((*b, 1), dtype=torch.float32, device=dev)
        if self.target_distance is None:
            return observation_spec
        flag = Categorical(2, shape=(*b, 1), dtype=torch.bool, device=dev)
        observation_spec[TASK_FALL] = flag
        observation_spec[TASK_SUCCESS] = flag.clone()
        return observation_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(forward={self.forward_dir.tolist()}, "
            f"target_distance={self.target_distance})"
        )
