r"""CVaRPPOLoss: the CVaR-constrained PPO baseline (CPPO) of Ying et al. 2022.

Ying, Zhou, Su, Yan, Chen, Zhu, "Towards Safe Reinforcement Learning via Constraining
Conditional Value-at-Risk", IJCAI 2022 (arXiv:2206.04436); authors' code:
github.com/yingchengyang/CPPO (``spinup/algos/pytorch/cppo/cppo.py``).

Problem, in this library's convention (``alpha`` = the tail fraction, return ``R(tau)`` =
undiscounted sum of rewards of a finished trajectory, worst = lower tail):

.. math::

    \max_\pi J(\pi) \quad \text{s.t.} \quad \mathrm{CVaR}^{\text{lower}}_\alpha(R) \ge \beta,
    \qquad
    \mathrm{CVaR}^{\text{lower}}_\alpha(R) = \max_\eta\ \eta - \tfrac1\alpha
        \mathbb E[(\eta - R)^+]

(Rockafellar & Uryasev 2000; the maximiser ``eta`` is the VaR). Lagrangian, maximised over
``(pi, eta)``, minimised over ``lambda >= 0``:
``L = J(pi) + lambda * (eta - E[(eta - R)^+] / alpha - beta)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torchrl.objectives import ClipPPOLoss

from firl_torchrl.objectives.ppo import RiskClipPPOLoss
from firl_torchrl.objectives.value import _next
from firl_torchrl.risk.cvar import check_alpha, cvar

__all__ = ["CVaRConstraintHook", "CVaRPPOLoss", "trajectory_returns"]


def trajectory_returns(
    reward: torch.Tensor,
    done: torch.Tensor,
    episode_reward: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Finished trajectories of a ``[*B, T]`` batch (time last): their returns and steps.

    A row of the batch is cut into segments at its ``done`` steps (the done step belongs
    to the segment it ends). A segment is *finished* when it ends with ``done`` inside the
    batch; the steps after the last ``done`` of a row belong to a trajectory that has not
    finished yet and get no segment.

    The return of a finished segment is ``episode_reward`` at its done step when given
    (TorchRL's :class:`~torchrl.envs.transforms.RewardSum` writes it, and it counts the
    rewards of an episode that began in an earlier batch), else the sum of the segment's
    rewards inside this batch (exact only for episodes that start inside the batch).

    Args:
        reward: ``[*B, T, 1]`` (or ``[*B, T]``).
        done: same shape, boolean.
        episode_reward: optional, same shape.

    Returns:
        ``(returns [N], segment [*B, T] long, finished [*B, T] bool)``: the ``N`` finished
        returns in row-major order of their done steps; the index into ``returns`` of each
        step's trajectory (``-1`` where not finished); the mask of steps that belong to a
        finished trajectory.

    Examples:
        >>> import torch
        >>> r = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
        >>> d = torch.tensor([[False, True, False, False]])
        >>> returns, seg, fin = trajectory_returns(r, d)
        >>> returns, seg, fin
        (tensor([3.]), tensor([[ 0,  0, -1, -1]]), tensor([[ True,  True, False, False]]))
    """
    if reward.shape != done.shape:
        raise ValueError(
            f"reward {tuple(reward.shape)} and done {tuple(done.shape)} must have the same shape."
        )
    if reward.ndim >= 2 and reward.shape[-1] == 1:
        reward, done = reward.squeeze(-1), done.squeeze(-1)
        if episode_reward is not None:
            episode_reward = episode_reward.squeeze(-1)
    batch_shape = reward.shape
    T = batch_shape[-1]
    r = reward.reshape(-1, T)
    d = done.reshape(-1, T).bool()
    rows = r.shape[0]
    seg_in_row = torch.cumsum(d.long(), dim=1) - d.long()
    n_done = d.long().sum(1, keepdim=True)
    finished = seg_in_row < n_done
    # global id of each (row, segment); T + 1 slots per row is more than enough
    offsets = torch.arange(rows, device=r.device).unsqueeze(1) * (T + 1)
    gid = offsets + seg_in_row
    if episode_reward is not None:
        er = episode_reward.reshape(-1, T)
        per_gid = torch.zeros(rows * (T + 1), dtype=r.dtype, device=r.device)
        per_gid[gid[d]] = er[d].to(r.dtype)
    else:
        per_gid = torch.zeros(rows * (T + 1), dtype=r.dtype, device=r.device)
        per_gid.index_add_(0, gid[finished], r[finished])
    # compact: finished segments in row-major order of their done steps
    done_gids = gid[d]
    returns = per_gid[done_gids]
    compact = torch.full((rows * (T + 1),), -1, dtype=torch.long, device=r.device)
    compact[done_gids] = torch.arange(done_gids.numel(), device=r.device)
    segment = torch.where(finished, compact[gid], torch.full_like(gid, -1))
    return returns, segment.reshape(batch_shape), finished.reshape(batch_shape)


class CVaRPPOLoss(RiskClipPPOLoss):
    r"""CPPO: clipped PPO with a trajectory-level CVaR constraint on the return.

    Per collected ``[*B, T]`` batch, after the value estimator (TorchRL's GAE by default),
    call :meth:`update_constraint` **once**. It

    1. finds the finished trajectories (:func:`trajectory_returns`) and their returns
       ``R_k``;
    2. subtracts the penalty ``p_k = (lambda / alpha) * (eta - R_k)^+`` from the advantage
       of the steps of trajectory ``k`` **in this batch, once** (the score-function gradient
       of the constraint term, ``-(lambda/alpha) E[grad log p(tau) (eta - R)^+]``), and
       records it under ``"cvar_penalty"``; calling it again on the same batch raises;
    3. updates ``eta`` and ``lambda`` from the data:
       ``lambda <- clip(lambda + lr_lagrange * (beta - g), 0, lagrange_max)`` with
       ``g = eta - mean_k (eta - R_k)^+ / alpha`` (projected gradient descent on the dual,
       as in the paper), and ``eta`` by ``eta_update``.

    The penalised advantage is then used by the clipped objective like any advantage
    (normalised with it when ``normalize_advantage=True``).

    In the recipes' loop this runs as the loss's per-batch hook (:meth:`batch_hooks`,
    :class:`CVaRConstraintHook`, the interface of :mod:`firl_torchrl.objectives.hooks`):
    :meth:`update_constraint` in the first epoch of a batch, and in every later epoch the
    same recorded penalty subtracted again from the recomputed advantage.

    Where this follows the paper, and where the authors' public code:

    * **paper**: the Lagrangian above; the penalty on the trajectory's score function;
      the dual step on ``lambda``; ``eta_update="gradient"``:
      ``eta <- eta + lr_eta * lambda * (1 - #{R_k < eta} / (alpha N))``.
    * **not the paper** (our default, ``eta_update="quantile"``): ``eta`` is set to the
      empirical VaR (the ``alpha``-quantile) of the batch's returns, the exact maximiser of
      the Lagrangian over ``eta``; it does not stall when ``lambda = 0``. The first batch
      also initialises ``eta`` this way when ``eta_init`` is ``None``, in both modes.
    * **authors' heuristics, offered, off by default**: ``penalty_clip`` caps ``p_k`` (the
      code caps it at ``cvar_clip_ratio * |V(s_t)|``; here an absolute cap);
      ``lagrange_max`` caps ``lambda`` (the code clips its multiplier to
      ``[0.001, 0.1]``). Not reproduced: the code's ``eta = nu_delay * mean(R)`` update and
      its per-step return estimates ``sum_{k<t} r_k + V(s_t)`` (we use finished returns).
    * **bug avoided**: the code subtracts the penalty buffer from the *whole* advantage
      buffer in every ``finish_path`` call (``adv_buf = adv_buf - valupdate_buf``), so early
      steps of an epoch are penalised once per later trajectory. Here each trajectory's
      penalty reaches its own steps exactly once (tested).

    Args:
        actor_network, critic_network: as in :class:`~torchrl.objectives.ClipPPOLoss`
            (a scalar critic writing ``"state_value"``).

    Keyword Args:
        threshold: ``beta``, the required lower bound on ``CVaR_alpha`` of the return.
        alpha: tail fraction in ``(0, 1]``. Defaults to ``0.1``.
        lr_lagrange: dual step size. Defaults to ``0.01``.
        lagrange_init: initial ``lambda >= 0``. Defaults to ``0.0``.
        lagrange_max: optional cap on ``lambda``.
        eta_update: ``"quantile"`` (default) or ``"gradient"`` (paper).
        lr_eta: step size of ``eta_update="gradient"``. Defaults to ``0.01``.
        eta_init: initial ``eta``; ``None`` (default) takes the first batch's VaR.
        penalty_clip: optional cap on each ``p_k``.
        **kwargs: ClipPPOLoss's (``clip_epsilon``, ``entropy_coeff``, ``critic_coeff``,
            ``normalize_advantage``, ``reduction``, ...).

    Outputs: ClipPPOLoss's, plus the diagnostics ``cvar_lagrange`` and ``cvar_eta``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.modules import MLP, ValueOperator
        >>> from firl_torchrl.modules import make_tanh_normal_actor
        >>> from firl_torchrl.objectives import CVaRPPOLoss
        >>> actor = make_tanh_normal_actor(action_dim=1, in_features=2)
        >>> critic = ValueOperator(MLP(in_features=2, out_features=1, num_cells=[8]), ["observation"])
        >>> loss = CVaRPPOLoss(actor, critic, threshold=-5.0, alpha=0.25, lagrange_init=1.0)
        >>> B, T = 4, 6
        >>> done = torch.zeros(B, T, 1, dtype=torch.bool)
        >>> done[:, 2] = True
        >>> td = TensorDict(
        ...     {
        ...         "observation": torch.randn(B, T, 2),
        ...         "next": {
        ...             "observation": torch.randn(B, T, 2),
        ...             "reward": -torch.rand(B, T, 1) * 4,
        ...             "done": done,
        ...             "terminated": done.clone(),
        ...         },
        ...     },
        ...     [B, T],
        ... )
        >>> with torch.no_grad():
        ...     td = actor(td)
        ...     td = loss.value_estimator(td)
        >>> stats = loss.update_constraint(td)
        >>> int(stats["num_trajectories"])
        4

        In a training loop the batch hook does this in epoch 0 (``hook.on_batch(td, 0)``);
        in a later epoch it subtracts the recorded penalty from the recomputed advantage:

        >>> (hook,) = loss.batch_hooks()
        >>> penalised = td["advantage"].clone()
        >>> with torch.no_grad():
        ...     td = loss.value_estimator(td)  # epoch 1 recomputes the advantage
        >>> hook.on_batch(td, epoch=1)
        {}
        >>> torch.equal(td["advantage"], penalised)
        True
        >>> out = loss(td)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_entropy', 'loss_objective']
    """

    @dataclass
    class _AcceptedKeys(ClipPPOLoss._AcceptedKeys):
        """ClipPPOLoss's keys plus the CPPO ones.

        Attributes:
            episode_reward: cumulative episode reward, read under ``"next"`` if present
                (TorchRL's RewardSum). Defaults to ``"episode_reward"``.
            cvar_penalty: where the per-step penalty is recorded. Defaults to
                ``"cvar_penalty"``.
        """

        episode_reward: NestedKey = "episode_reward"
        cvar_penalty: NestedKey = "cvar_penalty"

    default_keys = _AcceptedKeys

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        critic_network: TensorDictModule,
        *,
        threshold: float,
        alpha: float = 0.1,
        lr_lagrange: float = 0.01,
        lagrange_init: float = 0.0,
        lagrange_max: float | None = None,
        eta_update: Literal["quantile", "gradient"] = "quantile",
        lr_eta: float = 0.01,
        eta_init: float | None = None,
        penalty_clip: float | None = None,
        **kwargs,
    ):
        reduction = kwargs.get("reduction")
        if reduction is not None and reduction not in ("none", "mean", "sum"):
            raise ValueError(
                f"reduction must be 'none', 'mean' or 'sum', got reduction={reduction!r}."
            )
        super().__init__(actor_network, critic_network, **kwargs)
        self.alpha = check_alpha(alpha)
        for name, val in (("lr_lagrange", lr_lagrange), ("lr_eta", lr_eta)):
            if not (float(val) >= 0):
                raise ValueError(f"{name} must be >= 0, got {name}={val!r}.")
        if not float(lagrange_init) >= 0:
            raise ValueError(f"lagrange_init must be >= 0, got {lagrange_init!r}.")
        if lagrange_max is not None and not float(lagrange_max) >= float(lagrange_init):
            raise ValueError(
                f"lagrange_max must be >= lagrange_init, got {lagrange_max!r} < {lagrange_init!r}."
            )
        if penalty_clip is not None and not float(penalty_clip) > 0:
            raise ValueError(f"penalty_clip must be > 0 or None, got {penalty_clip!r}.")
        if eta_update not in ("quantile", "gradient"):
            raise ValueError(f"eta_update must be 'quantile' or 'gradient', got {eta_update!r}.")
        self.threshold = float(threshold)
        self.lr_lagrange = float(lr_lagrange)
        self.lr_eta = float(lr_eta)
        self.lagrange_max = None if lagrange_max is None else float(lagrange_max)
        self.eta_update = eta_update
        self.penalty_clip = None if penalty_clip is None else float(penalty_clip)
        device = self.entropy_coeff.device
        self.register_buffer("lagrange", torch.tensor(float(lagrange_init), device=device))
        self.register_buffer(
            "eta", torch.tensor(0.0 if eta_init is None else float(eta_init), device=device)
        )
        self.register_buffer("eta_initialized", torch.tensor(eta_init is not None, device=device))

    def _extra_out_keys(self) -> list[str]:
        return ["cvar_lagrange", "cvar_eta"]

    def _empirical_var(self, returns: torch.Tensor) -> torch.Tensor:
        # lower alpha-quantile: the largest eta with P(R < eta) <= alpha over the atoms
        sorted_r = returns.sort().values
        idx = min(max(math.ceil(self.alpha * sorted_r.numel()) - 1, 0), sorted_r.numel() - 1)
        return sorted_r[idx]

    def _penalty(self, tensordict: TensorDictBase):
        keys = self.tensor_keys
        reward = tensordict.get(_next(keys.reward), None)
        done = tensordict.get(_next(keys.done), None)
        if reward is None or done is None:
            raise KeyError(
                f"CVaRPPOLoss needs {_next(keys.reward)} and {_next(keys.done)} in the [B, T] batch."
            )
        if tensordict.batch_dims < 1:
            raise RuntimeError("update_constraint needs a [*B, T] batch with a time dimension.")
        ep = tensordict.get(_next(keys.episode_reward), None)
        returns, segment, finished = trajectory_returns(reward, done, ep)
        eta = self.eta
        if not bool(self.eta_initialized) and returns.numel():
            eta = self._empirical_var(returns.detach())
        per_traj = (self.lagrange / self.alpha) * (eta - returns).clamp_min(0)
        if self.penalty_clip is not None:
            per_traj = per_traj.clamp_max(self.penalty_clip)
        if returns.numel():
            step_penalty = torch.where(
                finished, per_traj[segment.clamp_min(0)], per_traj.new_zeros(())
            )
        else:
            step_penalty = torch.zeros(finished.shape, dtype=reward.dtype, device=reward.device)
        return returns, eta, step_penalty

    def _apply_penalty(self, tensordict: TensorDictBase, step_penalty: torch.Tensor) -> None:
        keys = self.tensor_keys
        if tensordict.get(keys.cvar_penalty, None) is not None:
            raise RuntimeError(
                f"the CVaR penalty has already been applied to this batch (key "
                f"{keys.cvar_penalty!r} present): apply it once per batch."
            )
        adv = tensordict.get(keys.advantage, None)
        if adv is None:
            raise KeyError(
                f"the advantage {keys.advantage!r} is missing: run loss.value_estimator(batch) "
                "before update_constraint(batch)."
            )
        pen = step_penalty.reshape(
            adv.shape[: step_penalty.ndim] + (1,) * (adv.ndim - step_penalty.ndim)
        )
        tensordict.set(keys.advantage, adv - pen.to(adv.dtype))
        tensordict.set(keys.cvar_penalty, pen.expand_as(adv).to(adv.dtype).clone())

    @torch.no_grad()
    def update_constraint(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Penalise the advantage of this ``[*B, T]`` batch in place, then update ``eta``/``lambda``.

        Call once per collected batch, after the value estimator and before splitting the
        batch into minibatches.

        Returns:
            a TensorDict of statistics: ``num_trajectories``, ``cvar`` (empirical lower
            ``CVaR_alpha`` of the returns, NaN without finished trajectories),
            ``constraint`` (``g(eta)`` with the pre-update ``eta``), ``penalty_mean`` (over
            steps), and the updated ``lagrange`` and ``eta``.
        """
        returns, eta, step_penalty = self._penalty(tensordict)
        self._apply_penalty(tensordict, step_penalty)
        n = returns.numel()
        nan = torch.tensor(float("nan"), device=self.eta.device)
        stats = {
            "num_trajectories": torch.tensor(n),
            "penalty_mean": step_penalty.float().mean(),
            "cvar": cvar(returns, self.alpha, tail="lower") if n else nan,
            "constraint": nan,
        }
        if n:
            g = eta - (eta - returns).clamp_min(0).mean() / self.alpha
            stats["constraint"] = g
            new_lagrange = (self.lagrange + self.lr_lagrange * (self.threshold - g)).clamp_min(0)
            if self.lagrange_max is not None:
                new_lagrange = new_lagrange.clamp_max(self.lagrange_max)
            if self.eta_update == "quantile":
                new_eta = self._empirical_var(returns)
            else:
                frac_bad = (returns < eta).float().mean()
                new_eta = eta + self.lr_eta * self.lagrange * (1 - frac_bad / self.alpha)
            self.lagrange.copy_(new_lagrange)
            self.eta.copy_(new_eta)
            self.eta_initialized.fill_(True)
        stats["lagrange"] = self.lagrange.clone()
        stats["eta"] = self.eta.clone()
        return TensorDict(stats)

    def batch_hooks(self) -> tuple[CVaRConstraintHook]:
        """The per-batch step of CPPO for a training loop: one :class:`CVaRConstraintHook`."""
        return (CVaRConstraintHook(self),)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.get(self.tensor_keys.advantage, None) is None:
            # a [B, T] batch without advantage: estimate it and penalise it here (no dual
            # update: forward may run many times on the same data)
            tensordict = tensordict.clone(False)
            with torch.no_grad():
                self.value_estimator(
                    tensordict,
                    params=self._cached_critic_network_params_detached,
                    target_params=self.target_critic_network_params,
                )
                _, _, step_penalty = self._penalty(tensordict)
                self._apply_penalty(tensordict, step_penalty)
        td_out = super().forward(tensordict)
        td_out.set("cvar_lagrange", self.lagrange.detach().clone())
        td_out.set("cvar_eta", self.eta.detach().clone())
        return td_out


class CVaRConstraintHook:
    """CPPO's per-batch step as a :class:`~firl_torchrl.objectives.hooks.BatchHook`.

    ``on_batch(data, epoch)`` runs after the value estimator, on the whole ``[*B, T]``
    batch of an iteration:

    * ``epoch == 0`` (a new batch): :meth:`CVaRPPOLoss.update_constraint` penalises the
      advantage once and takes the dual step; its statistics come back prefixed with
      ``cppo_`` (``cppo_lagrange``, ``cppo_eta``, ``cppo_cvar``, ...);
    * ``epoch > 0``: the value estimator has recomputed the advantage, so the penalty
      recorded under ``cvar_penalty`` is subtracted from it again (no dual step); nothing
      to report.

    Args:
        loss: the :class:`CVaRPPOLoss` whose constraint this is.

    Examples:
        >>> from torchrl.modules import MLP, ValueOperator
        >>> from firl_torchrl.modules import make_tanh_normal_actor
        >>> from firl_torchrl.objectives import CVaRPPOLoss
        >>> actor = make_tanh_normal_actor(action_dim=1, in_features=2)
        >>> critic = ValueOperator(MLP(in_features=2, out_features=1, num_cells=[8]), ["observation"])
        >>> CVaRPPOLoss(actor, critic, threshold=-5.0).batch_hooks()
        (CVaRConstraintHook(alpha=0.1, threshold=-5.0),)

        Both epochs on a batch: the :class:`CVaRPPOLoss` example.
    """

    def __init__(self, loss: CVaRPPOLoss) -> None:
        self.loss = loss

    def on_batch(self, data: TensorDictBase, epoch: int) -> dict[str, torch.Tensor]:
        if epoch == 0:
            return {f"cppo_{k}": v for k, v in self.loss.update_constraint(data).items()}
        keys = self.loss.tensor_keys
        data.set(keys.advantage, data.get(keys.advantage) - data.get(keys.cvar_penalty))
        return {}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(alpha={self.loss.alpha}, threshold={self.loss.threshold})"
