"""The Finsler cost on your own TorchRL env: ``FinslerTransform`` in velocity-only mode.

``FinslerTransform`` reads only TensorDict keys. An env without MuJoCo physics names the
entry that holds a velocity (``velocity_key=``); the cost then uses ``M = I`` and fixed
``up`` / ``normal`` / ``heading`` vectors. Here the env is a batch of point masses on a plane
tilted by ``SLOPE_DEG`` about the x axis, written from scratch as a TorchRL ``EnvBase``; the
transform prices each step, shapes the reward (``reward = task_reward - reward_coef * F``) and
shows the asymmetry the drift term adds: climbing costs more than descending at the same speed.

Run: ``python examples/own_env_finsler.py`` (a few seconds).
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")  # TorchRL's INFO lines (before its import)

import torch  # noqa: E402
from tensordict import TensorDict, TensorDictBase  # noqa: E402
from torchrl.data import Bounded, Composite, Unbounded  # noqa: E402
from torchrl.envs import EnvBase, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import firl_torchrl as firl  # noqa: E402

SLOPE_DEG = 12.0
DT = 0.05


class TiltedPlane(EnvBase):
    """``N`` point masses on a tilted plane: the action is a plan-view acceleration, the task
    reward the uphill progress (``+y``); ``"velocity"`` is the world-frame velocity ``[N, 3]``."""

    def __init__(self, num_envs: int = 8, horizon: int = 100):
        super().__init__(batch_size=torch.Size([num_envs]))
        self.horizon = horizon
        n = num_envs
        self.observation_spec = Composite(
            observation=Unbounded((n, 4)), velocity=Unbounded((n, 3)), shape=(n,)
        )
        self.action_spec = Bounded(-1.0, 1.0, (n, 2))
        self.reward_spec = Unbounded((n, 1))
        self._s = math.sin(math.radians(SLOPE_DEG))
        self._c = math.cos(math.radians(SLOPE_DEG))

    def _world_velocity(self, vel: torch.Tensor) -> torch.Tensor:
        # plan-view (along-slope) velocity -> world frame: climbing y raises z
        return torch.stack([vel[:, 0], vel[:, 1] * self._c, vel[:, 1] * self._s], -1)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self.batch_size[0]
        self._pos, self._vel = torch.zeros(n, 2), torch.zeros(n, 2)
        self._t = torch.zeros(n, dtype=torch.long)
        return self._observe()

    def _observe(self) -> TensorDictBase:
        return TensorDict(
            {
                "observation": torch.cat([self._pos, self._vel], -1),
                "velocity": self._world_velocity(self._vel),
            },
            self.batch_size,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        accel = tensordict["action"].clamp(-1, 1)
        gravity = torch.tensor([0.0, -9.81 * self._s * 0.1])  # a weak pull downhill
        self._vel = 0.9 * self._vel + DT * (accel + gravity)
        self._pos = self._pos + DT * self._vel
        self._t += 1
        out = self._observe()
        out["reward"] = (DT * self._vel[:, 1:2]).clone()  # uphill progress
        done = (self._t >= self.horizon).unsqueeze(-1)
        out["done"], out["terminated"] = done, torch.zeros_like(done)
        return out

    def _set_seed(self, seed: int | None) -> None:
        torch.manual_seed(0 if seed is None else seed)


def finsler_transform(reward_coef: float = 0.0) -> firl.FinslerTransform:
    """The cost on the tilted plane: up = world z, the plane's normal, heading = uphill."""
    s, c = math.sin(math.radians(SLOPE_DEG)), math.cos(math.radians(SLOPE_DEG))
    return firl.FinslerTransform(
        w_energy=1.0,
        w_drift=2.0,
        w_friction=0.5,
        velocity_key="velocity",
        up=(0.0, 0.0, 1.0),
        normal=(0.0, -s, c),
        heading=(0.0, c, s),
        reward_coef=reward_coef,
    )


def make_env(reward_coef: float = 0.1) -> TransformedEnv:
    """The env with the Finsler cost as reward shaping."""
    return TransformedEnv(TiltedPlane(), finsler_transform(reward_coef))


def constant_policy(direction: float):
    """Push along ``+y`` (``direction=1``, uphill) or ``-y`` (downhill) at full strength."""

    def policy(td: TensorDictBase) -> TensorDictBase:
        action = torch.zeros(*td.batch_size, 2)
        action[..., 1] = direction
        td["action"] = action
        return td

    return policy


def main() -> dict[str, float]:
    env = make_env()
    check_env_specs(env)  # the cost is in the specs, written at reset and at every step
    out = {}
    for name, direction in (("uphill", 1.0), ("downhill", -1.0)):
        td = env.rollout(50, constant_policy(direction))
        cost = td["next", "finsler_cost"]  # [8, 50, 1] float32
        shaped = td["next", "task_reward"] - 0.1 * cost
        assert torch.allclose(td["next", "reward"], shaped)  # reward = task - 0.1 F
        out[f"rollout_{name}"] = float(cost.mean())
        print(f"rollout pushing {name:>8}: mean F {out[f'rollout_{name}']:.3f} per step")
    # the same speed both ways, on a hand-built TensorDict (the transform needs no env)
    finsler = finsler_transform()  # cost only: a hand-built TensorDict has no reward
    v = TiltedPlane()._world_velocity(torch.tensor([[0.0, 1.0]]))  # 1 m/s straight uphill
    up, down = (finsler(TensorDict({"velocity": x}, [1]))["finsler_cost"] for x in (v, -v))
    out["F_up"], out["F_down"] = float(up), float(down)
    print(f"F(x, v) = {out['F_up']:.3f} uphill, F(x, -v) = {out['F_down']:.3f} downhill: climbing")
    print("pays the drift term, descending does not (an asymmetric Finsler norm)")
    return out


if __name__ == "__main__":
    main()
