r"""Train FiRL's losses on a finite MDP and judge the result against the exact solver.

The recipe of the ground-truth tests (``tests/test_nested_cvar.py``), top to bottom (CleanRL-style, TorchRL parts):
a :class:`~firl_torchrl.envs.tabular.TabularEnv` (batched), TorchRL's
:class:`~torchrl.collectors.Collector`, a categorical actor and the nested-CVaR critic
(:func:`~firl_torchrl.modules.make_nested_cvar_critic`), :class:`~firl_torchrl.objectives.FiRLNestedLoss`
with its :class:`~firl_torchrl.objectives.NestedCVaR` estimator, a Polyak target critic
(:class:`~torchrl.objectives.SoftUpdate`) for the bootstrap ``V_alpha(x')``, and Adam.
:func:`greedy_report` then reads the trained actor and critic on every state, so that a test
can compare them with :meth:`~firl_torchrl.exact.TabularMDP.solve`.

**Why a target critic.** The Rockafellar-Uryasev target ``q + min(y - q, 0) / alpha`` reacts
to ``y`` with slope ``1/alpha`` below the VaR atom ``q``. Where the one-step target has a point
mass (a deterministic move, 99% of the time), an atom ``q`` that lags behind a falling ``y``
puts nearly every sample below it, and the bootstrap expands by ``gamma / alpha`` instead of
contracting (on the corridor without a target critic ``V_alpha(entry)`` runs away; the
measurement: docs/notes/2026-12-23_house.md). A slowly moving target for ``V_alpha(x')`` gives the atoms time to
track ``y``, and the iteration contracts again.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.objectives import SoftUpdate

from firl_torchrl import keys
from firl_torchrl.envs.tabular import TabularEnv
from firl_torchrl.exact import TabularMDP
from firl_torchrl.modules import make_categorical_actor, make_nested_cvar_critic
from firl_torchrl.objectives import FiRLNestedLoss

__all__ = [
    "PremiumRun",
    "TabularRun",
    "greedy_report",
    "premium_report",
    "train_tabular",
    "train_tabular_premium",
]


@dataclass
class TabularRun:
    """What :func:`train_tabular` returns: the modules and a per-iteration log."""

    actor: torch.nn.Module
    critic: torch.nn.Module
    loss: FiRLNestedLoss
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
    """Train a categorical actor and a nested-CVaR critic on ``mdp`` with :class:`FiRLNestedLoss`.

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
    loss = FiRLNestedLoss(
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


# ----------------------------------------------------------------- the risk-premium learner
@dataclass
class PremiumRun:
    """What :func:`train_tabular_premium` returns: the modules, the last batch's state-action
    visit counts ``[S, A]`` and a per-iteration log."""

    actor: torch.nn.Module
    critic: torch.nn.Module
    loss: torch.nn.Module
    counts: torch.Tensor
    history: list[dict[str, float]] = field(default_factory=list)


class _PolicyTable(torch.nn.Module):
    """Fixed logits ``log pi[s]`` of a given stochastic policy, read at the state index."""

    def __init__(self, probs: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("logits", probs.clamp_min(1e-30).log().float())

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.logits[state]


def _fixed_actor(probs: torch.Tensor) -> torch.nn.Module:
    from tensordict.nn import InteractionType, TensorDictModule
    from torchrl.modules import ProbabilisticActor

    from firl_torchrl.envs.tabular import TABULAR_STATE

    net = TensorDictModule(_PolicyTable(probs), in_keys=[TABULAR_STATE], out_keys=["logits"])
    return ProbabilisticActor(
        net,
        in_keys=["logits"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        default_interaction_type=InteractionType.RANDOM,
    )


def train_tabular_premium(
    mdp: TabularMDP,
    *,
    alpha: float,
    gamma: float = 0.99,
    seed: int = 0,
    iterations: int = 60,
    num_envs: int = 256,
    steps: int = 32,
    epochs: int = 8,
    minibatches: int = 1,
    lr: float = 3e-3,
    anneal_lr: bool = False,
    lmbda: float = 0.95,
    entropy_coeff: float = 0.01,
    hidden: tuple[int, ...] = (64,),
    polyak: float | None = 0.95,
    horizon: int | None = None,
    fixed_policy: torch.Tensor | None = None,
    event_key=keys.TASK_FALL,
    event_logit_init: float = -5.0,
) -> PremiumRun:
    """Train the risk-premium learner (:class:`~firl_torchrl.objectives.FiRLLoss`) on ``mdp``.

    Each iteration collects ``num_envs * steps`` transitions with TorchRL's ``Collector``
    (``[num_envs, steps]``, persistent episodes), then runs ``epochs`` full-batch updates;
    before each, :class:`~firl_torchrl.objectives.RiskPremiumGAE` recomputes ``kappa`` from the
    event head and GAE(``lmbda``) on ``r + kappa`` with the current ``V`` (the head's targets
    bootstrap on the Polyak target critic, ``polyak`` per update; ``None``: on ``V`` itself).

    Keyword Args:
        alpha: CVaR level in ``(0, 1]`` (1: PPO with GAE).
        gamma: discount per step.
        seed: seeds torch (the networks) and the env.
        iterations, num_envs, steps, epochs, lr: the budget.
        minibatches: updates per epoch (a random split of the batch; 1: full batch).
        anneal_lr: decay the learning rate linearly to 0 over the iterations.
        lmbda: GAE lambda.
        entropy_coeff: PPO's entropy bonus.
        hidden: hidden widths of the actor, ``V`` and the head (on ``mdp.observation()``).
        horizon: truncation of the env (default ``mdp``'s).
        fixed_policy: ``[S, A]`` action probabilities: collect with this policy and train only
            the critic and the head (the improvement-step check); default: learn the actor.
        event_key: the event flag the head classifies (default the fall flag).
        event_logit_init: the head's prior event logit (``sigmoid(-5) = 0.7%``).

    Returns:
        :class:`PremiumRun`.
    """
    from firl_torchrl.envs.tabular import TABULAR_STATE
    from firl_torchrl.modules import make_risk_premium_critic
    from firl_torchrl.objectives import FiRLLoss

    torch.manual_seed(seed)
    env = TabularEnv(mdp, num_envs=num_envs, horizon=horizon, seed=seed)
    obs_dim = env.observation_spec["observation"].shape[-1]
    if fixed_policy is None:
        actor = make_categorical_actor(mdp.num_actions, in_features=obs_dim, num_cells=hidden)
    else:
        actor = _fixed_actor(mdp.policy_matrix(fixed_policy))
    critic = make_risk_premium_critic(
        in_features=obs_dim,
        action_spec=env.action_spec,
        num_cells=hidden,
        event_logit_init=event_logit_init,
    )
    delay = polyak is not None
    loss = FiRLLoss(
        actor,
        critic,
        alpha=alpha,
        entropy_coeff=entropy_coeff,
        normalize_advantage=False,
        delay_value=delay,
    )
    loss.set_keys(event=event_key)
    loss.make_value_estimator(gamma=gamma, lmbda=lmbda)
    target = loss.make_target_updater(polyak) if delay else None
    tp = loss.target_estimator_kwargs()
    params = [p for p in (critic.parameters() if fixed_policy is not None else loss.parameters())]
    optim = torch.optim.Adam([p for p in params if p.requires_grad], lr=lr)
    collector = Collector(
        env,
        actor,
        frames_per_batch=num_envs * steps,
        total_frames=iterations * num_envs * steps,
        auto_register_policy_transforms=False,
    )
    S, A = mdp.num_states, mdp.num_actions
    history, counts = [], torch.zeros(S, A)
    try:
        for it, data in enumerate(collector):
            data = data.reshape(num_envs, steps)  # [N, T] for GAE
            if anneal_lr:
                for group in optim.param_groups:
                    group["lr"] = lr * (1.0 - it / iterations)
            for _ in range(epochs):
                with torch.no_grad():
                    loss.value_estimator(data, **tp)
                flat = data.reshape(-1)
                for idx in torch.randperm(flat.numel()).chunk(minibatches):
                    out = loss(flat[idx])
                    total = out["loss_critic"] + out["loss_premium"]
                    if fixed_policy is None:
                        total = total + out["loss_objective"] + out["loss_entropy"]
                    optim.zero_grad(set_to_none=True)
                    total.backward()
                    optim.step()
                    if target is not None:
                        target.step()
            collector.update_policy_weights_()
            s, a = data[TABULAR_STATE].reshape(-1), data["action"].reshape(-1)
            counts = torch.zeros(S, A).index_put_((s, a), torch.ones(s.numel()), accumulate=True)
            history.append(
                {
                    "iteration": it + 1,
                    "kappa": float(out["kappa"]),
                    "event_prob": float(out["event_prob"]),
                    "entropy": float(out["entropy"]),
                    "reward": float(data["next", "reward"].mean()),
                }
            )
    finally:
        collector.shutdown()
    return PremiumRun(actor, critic, loss, counts, history)


@torch.no_grad()
def premium_report(run: PremiumRun, mdp: TabularMDP) -> dict[str, torch.Tensor]:
    """The trained premium learner read on every state and pair of ``mdp``.

    Returns:
        ``{"probs": [S, A] the actor's action probabilities, "greedy": [S], "value": [S]
        V(s), "kappa": [S, A] the head's premium, "p_event": [S, A] the head's p(event)}``
        (probs from the actor's ``logits``; for a fixed-policy run, that policy).
    """
    from firl_torchrl.envs.tabular import TABULAR_STATE

    S, A = mdp.num_states, mdp.num_actions
    obs = TensorDict({"observation": mdp.observation(), TABULAR_STATE: torch.arange(S)}, [S])
    logits = run.actor.module[0](obs.clone())["logits"]
    probs = torch.softmax(logits, -1)
    value = run.critic(obs.clone())["state_value"].squeeze(-1)
    pairs = TensorDict(
        {
            "observation": mdp.observation()[:, None].expand(S, A, -1),
            "action": torch.arange(A)[None].expand(S, A),
        },
        [S, A],
    )
    est = run.loss.value_estimator
    kappa = est.premium(pairs).squeeze(-1)
    head = run.critic.head(pairs.clone())
    p_event = torch.sigmoid(head.get(run.critic.head_keys[0])).squeeze(-1)
    kappa = torch.where(mdp.terminal[:, None], 0.0, kappa)
    return {
        "probs": probs,
        "greedy": probs.argmax(-1),
        "value": value,
        "kappa": kappa,
        "p_event": p_event,
    }
