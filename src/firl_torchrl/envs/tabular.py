r"""A torch-batched TorchRL env over a finite MDP: :class:`TabularEnv`.

:class:`TabularEnv` simulates a :class:`~firl_torchrl.exact.TabularMDP` for ``num_envs``
episodes at once, so a learned agent can be judged against the exact optimum
(:meth:`TabularMDP.solve <firl_torchrl.exact.TabularMDP.solve>`) of the very MDP it trains on.
The MDP's conventions (rewards, terminal states, entry rewards) are those of
:mod:`firl_torchrl.exact.mdp`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from firl_torchrl import keys
from firl_torchrl._deprecated import moved
from firl_torchrl.exact import mdp as _mdp

if TYPE_CHECKING:
    from firl_torchrl.exact.mdp import TabularMDP

__all__ = ["TabularEnv", "TABULAR_STATE"]

#: the integer state written by :class:`TabularEnv` (``[N]`` int64)
TABULAR_STATE = ("tabular", "state")

# moved to firl_torchrl.exact (one release of the old path, with a DeprecationWarning)
__getattr__ = moved(
    __name__,
    {
        name: "firl_torchrl.exact"
        for name in (
            "TabularMDP",
            "three_state_example",
            "corridor",
            "lattice_fall_mdp",
            "lattice_goal_and_start",
        )
    },
)


class TabularEnv(EnvBase):
    r"""A torch-batched TorchRL env that simulates a :class:`TabularMDP` (``batch_size [N]``).

    Keys: ``"observation"`` ``[N, D]`` float32 (``mdp.observation()``, one-hot by default),
    ``("tabular", "state")`` ``[N]`` int64 (the state index, useful for tests and exact
    comparisons), ``"action"`` ``[N]`` int64 in ``[0, A)`` (``Categorical(n=A)``: what
    :func:`firl_torchrl.modules.make_categorical_actor` writes), ``"reward"`` ``[N, 1]``
    float32 (``reward[s, a] + terminal_reward[s']``), ``done`` / ``terminated`` /
    ``truncated`` ``[N, 1]`` bool (``terminated``: entered a terminal state; ``truncated``:
    ``horizon`` steps without terminating) and, when the MDP declares success or fall states,
    ``("task", "success")`` / ``("task", "fall")`` ``[N, 1]`` bool (``keys.TASK_SUCCESS`` /
    ``keys.TASK_FALL``: this step entered such a state; ``False`` at reset).

    Finished envs are reset per env through the ``"_reset"`` mask (collectors,
    ``rollout(..., break_when_any_done=False)``). Randomness (starts, successors) comes from
    the env's own ``torch.Generator`` (:meth:`set_seed`); a step is a handful of indexing
    ops, no Python loop over envs.

    Args:
        mdp: the MDP.
        num_envs: batch size ``N``.
        horizon: steps before truncation (default ``mdp.info["horizon"]``, else 1000).
        seed: generator seed (``None``: drawn from torch's global generator).
        device: where the tables and outputs live.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> from firl_torchrl.envs.tabular import TabularEnv
        >>> from firl_torchrl.exact import three_state_example
        >>> env = TabularEnv(three_state_example(), num_envs=4, seed=0)
        >>> check_env_specs(env)
        >>> env.rollout(3, break_when_any_done=False)["next", "reward"].shape
        torch.Size([4, 3, 1])
    """

    def __init__(
        self,
        mdp: TabularMDP,
        num_envs: int = 1,
        horizon: int | None = None,
        seed: int | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        if not isinstance(mdp, _mdp.TabularMDP):
            raise ValueError(f"mdp must be a TabularMDP, got {type(mdp).__name__}.")
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got num_envs={num_envs!r}.")
        self.horizon = mdp._horizon(horizon)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.mdp, self.num_envs = mdp, num_envs
        dev = self.device
        ns, pr, rw = mdp._absorbing()
        self._ns, self._pr = ns.to(dev), pr.to(torch.float32).to(dev)
        self._rw = rw.to(torch.float32).to(dev)
        self._entry = mdp.terminal_reward.to(torch.float32).to(dev)
        self._terminal = mdp.terminal.to(dev)
        self._success, self._fall = mdp.success_states.to(dev), mdp.fall_states.to(dev)
        self._task = bool(mdp.success_states.any() or mdp.fall_states.any())
        self._obs = mdp.observation().to(dev)
        self._start = mdp.start.to(torch.float32).to(dev)
        self._s = torch.zeros(num_envs, dtype=torch.long, device=dev)
        self._t = torch.zeros(num_envs, dtype=torch.long, device=dev)
        self._generator = torch.Generator(device=dev)
        self._make_specs()
        if seed is None:
            seed = int(torch.randint(0, 2**62, (), dtype=torch.int64).item())
        self.set_seed(seed)

    def _make_specs(self) -> None:
        bs, dev, mdp = self.batch_size, self.device, self.mdp

        def flag() -> Categorical:
            return Categorical(n=2, shape=(*bs, 1), dtype=torch.bool, device=dev)

        obs = {
            "observation": Unbounded(
                shape=(*bs, self._obs.shape[-1]), dtype=torch.float32, device=dev
            ),
            "tabular": Composite(
                state=Categorical(n=mdp.num_states, shape=bs, dtype=torch.int64, device=dev),
                shape=bs,
                device=dev,
            ),
        }
        self.observation_spec = Composite(obs, shape=bs, device=dev)
        if self._task:
            self.observation_spec[keys.TASK_SUCCESS] = flag()
            self.observation_spec[keys.TASK_FALL] = flag()
        self.action_spec = Categorical(n=mdp.num_actions, shape=bs, dtype=torch.int64, device=dev)
        self.reward_spec = Unbounded(shape=(*bs, 1), dtype=torch.float32, device=dev)
        self.done_spec = Composite(
            {"done": flag(), "terminated": flag(), "truncated": flag()}, shape=bs, device=dev
        )

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.randint(0, 2**62, (), dtype=torch.int64).item())
        self._generator.manual_seed(int(seed))

    def _out(
        self,
        success: torch.Tensor,
        fall: torch.Tensor,
        terminated: torch.Tensor,
        truncated: torch.Tensor,
        reward: torch.Tensor | None,
    ) -> TensorDictBase:
        s = self._s
        out: dict[str, Any] = {
            "observation": self._obs[s],
            "tabular": {"state": s.clone()},
            "done": (terminated | truncated).unsqueeze(-1),
            "terminated": terminated.unsqueeze(-1),
            "truncated": truncated.unsqueeze(-1),
        }
        if reward is not None:
            out["reward"] = reward.unsqueeze(-1)
        td = TensorDict(out, batch_size=self.batch_size, device=self.device)
        if self._task:
            td.set(keys.TASK_SUCCESS, success.unsqueeze(-1))
            td.set(keys.TASK_FALL, fall.unsqueeze(-1))
        return td

    @torch.no_grad()
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self.num_envs
        fresh = torch.multinomial(self._start, n, replacement=True, generator=self._generator)
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        if mask is None:
            self._s.copy_(fresh)
            self._t.zero_()
        else:
            m = mask.reshape(n)
            self._s.copy_(torch.where(m, fresh, self._s))
            self._t.masked_fill_(m, 0)
        false = torch.zeros(n, dtype=torch.bool, device=self.device)
        return self._out(false, false, false, false, None)

    @torch.no_grad()
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        n, s = self.num_envs, self._s
        a = tensordict.get("action")
        if a.shape == (n, self.mdp.num_actions) and a.dtype == torch.bool:
            a = a.long().argmax(-1)  # a one-hot action
        a = a.reshape(n).long()
        j = torch.multinomial(self._pr[s, a], 1, generator=self._generator).view(-1)
        s2 = self._ns[s, a, j]
        was_terminal = self._terminal[s]
        reward = self._rw[s, a] + self._entry[s2] * ~was_terminal
        self._s.copy_(s2)
        self._t.add_(1)
        terminated = self._terminal[s2]
        truncated = (self._t >= self.horizon) & ~terminated
        entered = ~was_terminal
        return self._out(
            self._success[s2] & entered, self._fall[s2] & entered, terminated, truncated, reward
        )

    @property
    def state(self) -> torch.Tensor:
        """The current state indices ``[N]`` (a copy)."""
        return self._s.clone()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_states={self.mdp.num_states}, num_actions="
            f"{self.mdp.num_actions}, num_envs={self.num_envs}, horizon={self.horizon})"
        )


# ------------------------------------------------------------------------- toy MDPs
