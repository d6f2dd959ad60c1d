r"""Train FiRL's losses on a finite MDP and judge the result against the exact solver.

The recipe of issue 9's ground-truth tests, top to bottom (CleanRL-style, TorchRL parts):
a :class:`~firl_torchrl.envs.tabular.TabularEnv` (batched), TorchRL's
:class:`~torchrl.collectors.Collector`, a categorical actor and the nested-CVaR critic
(:func:`~firl_torchrl.modules.make_nested_cvar_critic`), :class:`~firl_torchrl.objectives.FiRLLoss`
with its :class:`~firl_torchrl.objectives.NestedCVaR` estimator, a Polyak target critic
(:class:`~torchrl.objectives.SoftUpdate`) for the bootstrap ``V_alpha(x')``, and Adam.
:func:`greedy_report` then reads the trained actor and critic on every state, so that a test
can compare them with :meth:`~firl_torchrl.envs.tabular.TabularMDP.solve`.

**Why a target critic.** The Rockafellar-Uryasev target ``q + min(y - q, 0) / alpha`` reacts
to ``y`` with slope ``1/alpha`` below the VaR atom ``q``. Where the one-step target has a point
mass (a deterministic move, 99% of the time), an atom ``q`` that lags behind a falling ``y``
puts nearly every sample below it, and the bootstrap expands by ``gamma / alpha`` instead of
contracting. Measured on the corridor without a target critic: ``V_alpha(entry)`` ran away to
-229 .. -375 (exact 6.28). A slowly moving target for ``V_alpha(x')`` gives the atoms time to
track ``y``, and the iteration contracts again.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.objectives import SoftUpdate

from firl_torchrl.envs.tabular import TabularEnv, TabularMDP
from firl_torchrl.modules import make_categorical_actor, make_nested_cvar_critic
from firl_torchrl.objectives import FiRLLoss

__all__ = ["TabularRun", "greedy_report", "train_tabular"]


@dataclass
class TabularRun:
    """What :func:`train_tabular` returns: the modules and a per-iteration log."""

    actor: torch.nn.Module
    critic: torch.nn.Module
    loss: FiRLLoss
    history: list[dict[str, float]] = field(default_factory=list)


def train_tabular(
    mdp: TabularMDP,
    *,
    alpha: float,
    gamma: float = 0.99,
    seed: int = 0,
    iterations: int = 60,
    num_envs: int = 64,
    steps: int = 16,
    epochs: int = 8,
    lr: float = 1e-2,
    entropy_coeff: float = 0.01,
    num_quantiles: int = 16,
    hidden: tuple[int, ...] = (64,),
    polyak: float = 0.95,
    kappa: float = 1.0,
    horizon: int | None = None,
    action_conditioned: bool = False,
) -> TabularRun:
    """Train a categorical actor and a nested-CVaR critic on ``mdp`` with :class:`FiRLLoss`.

    Each iteration collects ``num_envs * steps`` transitions with TorchRL's ``Collector``,
    then runs ``epochs`` full-batch updates; before each update the :class:`NestedCVaR`
    targets are recomputed with the current critic for ``q_alpha(x)`` / ``V_alpha(x)`` and
    the Polyak target critic (``polyak`` = TorchRL's ``SoftUpdate(eps=...)``, per update)
    for ``V_alpha(x')``.

    Args:
        mdp: the finite MDP (its ``observation()`` is the actor's and critic's input).

    Keyword Args:
        alpha: CVaR level in ``(0, 1]`` (1: risk-neutral TD(0) actor-critic).
        gamma: discount per step.
        seed: seeds torch (the networks) and the env.
        iterations, num_envs, steps, epochs, lr: the budget.
        entropy_coeff: the entropy floor (the CVaR counts the policy's own noise as risk).
        num_quantiles, hidden, kappa: the critic.
        polyak: target-critic smoothing per update, in ``[0, 1)``.
        horizon: truncation of the env (default ``mdp``'s).
        action_conditioned: the critic's tail atoms are those of ``y`` given the action
            (:class:`~firl_torchrl.modules.NestedCVaRQCritic`); default: a state-only critic.

    Returns:
        :class:`TabularRun`.
    """
    torch.manual_seed(seed)
    env = TabularEnv(mdp, num_envs=num_envs, horizon=horizon, seed=seed)
    obs_dim = env.observation_spec["observation"].shape[-1]
    actor = make_categorical_actor(mdp.num_actions, in_features=obs_dim, num_cells=hidden)
    critic = make_nested_cvar_critic(
        num_quantiles,
        in_features=obs_dim,
        num_cells=hidden,
        num_actions=mdp.num_actions if action_conditioned else None,
    )
    loss = FiRLLoss(
        actor,
        critic,
        alpha=alpha,
        kappa=kappa,
        entropy_coeff=entropy_coeff,
        normalize_advantage=False,
        delay_value=True,
    )
    loss.make_value_estimator(gamma=gamma)
    target = SoftUpdate(loss, eps=polyak)
    optim = torch.optim.Adam(loss.parameters(), lr=lr)
    collector = Collector(
        env,
        actor,
        frames_per_batch=num_envs * steps,
        total_frames=iterations * num_envs * steps,
        auto_register_policy_transforms=False,
    )
    history = []
    try:
        for it, data in enumerate(collector):
            data = data.reshape(-1)
            for _ in range(epochs):
                with torch.no_grad():
                    loss.value_estimator(data, target_params=loss.target_critic_network_params)
                out = loss(data)
                total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                optim.zero_grad(set_to_none=True)
                total.backward()
                optim.step()
                target.step()
            collector.update_policy_weights_()
            history.append(
                {
                    "iteration": it + 1,
                    "cvar_value": float(out["cvar_value"]),
                    "entropy": float(out["entropy"]),
                    "reward": float(data["next", "reward"].mean()),
                }
            )
    finally:
        collector.shutdown()
    return TabularRun(actor, critic, loss, history)


@torch.no_grad()
def greedy_report(run: TabularRun, mdp: TabularMDP) -> dict[str, torch.Tensor]:
    """The trained modules read on every state of ``mdp``.

    Returns:
        ``{"probs": [S, A] action probabilities, "greedy": [S] argmax actions,
        "value": [S] the critic's V_alpha}``.
    """
    obs = TensorDict({"observation": mdp.observation()}, [mdp.num_states])
    logits = run.actor.module[0](obs.clone())["logits"]
    probs = torch.softmax(logits, -1)
    out = run.critic(obs.clone())
    return {
        "probs": probs,
        "greedy": probs.argmax(-1),
        "value": out["state_value"].squeeze(-1),
    }
