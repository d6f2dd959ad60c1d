r"""A fall penalty on the reward: :class:`FallCost`."""

from __future__ import annotations

from typing import Any

from torchrl.envs import Transform

from firl_torchrl import keys

__all__ = ["FallCost"]


class FallCost(Transform):
    r"""Subtracts ``coef * fall`` from the reward at every step (``fall``: the task's flag).

    .. math:: r_t \leftarrow r_t - \text{coef} \cdot \mathbb{1}[\text{fall}_t]

    The recipes append it after the shaping :class:`~firl_torchrl.transforms.FinslerTransform`
    with ``coef = reward_coef / dt * fall_penalty``: the per-step training cost is then
    ``c_t = F_t dt + fall_penalty * fall_t`` (the evaluation's episode cost,
    :func:`firl_torchrl.evaluation.metrics.episode_cost`, summed over the episode) and
    ``reward = task_reward - (reward_coef / dt) * c_t``. ``"task_reward"`` (written by the
    FinslerTransform) keeps the untouched task reward.

    Args:
        coef: non-negative penalty per fall (reward units).
        fall_key: the task's per-step fall flag (``[..., 1]`` bool).
        reward_key: the reward entry shaped.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.transforms import FallCost
        >>> t = FallCost(4.0)
        >>> td = TensorDict({"reward": torch.ones(2, 1),
        ...                  "task": {"fall": torch.tensor([[True], [False]])}}, [2])
        >>> t._call(td)["reward"].squeeze(-1)
        tensor([-3.,  1.])
    """

    def __init__(
        self,
        coef: float,
        *,
        fall_key: Any = keys.TASK_FALL,
        reward_key: Any = "reward",
    ) -> None:
        if not (isinstance(coef, (int, float)) and coef >= 0):
            raise ValueError(
                f"coef must be a non-negative number (reward -= coef * fall), got coef={coef!r}."
            )
        super().__init__(in_keys=[fall_key], out_keys=[reward_key])
        self.coef = float(coef)
        self.fall_key, self.reward_key = fall_key, reward_key

    def _call(self, next_tensordict):
        reward = next_tensordict.get(self.reward_key, None)
        fall = next_tensordict.get(self.fall_key, None)
        if reward is None or fall is None:
            raise KeyError(
                f"FallCost needs {self.reward_key!r} and {self.fall_key!r} in the step data; "
                "set task.fall_cost=false for a task without a fall flag."
            )
        next_tensordict.set(self.reward_key, reward - self.coef * fall.to(reward.dtype))
        return next_tensordict

    def _reset(self, tensordict, tensordict_reset):
        return tensordict_reset

    def extra_repr(self) -> str:
        return f"coef={self.coef}"
