"""The one-step nested learner's loss (``method=firl_nested``) in a plain TorchRL training loop
(no recipes, no hydra).

The pieces a TorchRL user already knows: an env, a ``Collector``, a ``ProbabilisticActor``
and a critic, a ``LossModule`` with its value estimator, and Adam. firl-torchrl supplies the
risk-sensitive ones: the nested-CVaR critic (``K`` tail atoms and ``V_alpha``), its estimator
``NestedCVaR`` (the one-step CVaR advantage) and ``FiRLNestedLoss`` (clipped PPO on that advantage,
the quantile regression of the critic). The env is ``DirectionalTerrain``, a torch-batched
point robot on a slope whose reward already carries the task; the Finsler cost could shape it
(``FinslerTransform(reward_coef=...)``), as in ``own_env_finsler.py``. ``method=firl`` is the
risk-premium learner (``FiRLLoss``, ``RiskPremiumGAE``, the premium critic: docs/risk.md).

Run: ``python examples/own_loss_loop.py`` (about 10 s on one CPU core).
"""

from __future__ import annotations

import torch
from torchrl.collectors import Collector

import firl_torchrl as firl
from firl_torchrl.modules import make_nested_cvar_critic, make_tanh_normal_actor
from firl_torchrl.objectives import FiRLNestedLoss


def main(iterations: int = 4, num_envs: int = 16, steps: int = 32, seed: int = 0) -> list[float]:
    """Train for ``iterations`` batches; returns the mean reward of each batch."""
    torch.manual_seed(seed)
    env = firl.envs.make_env("DirectionalTerrain", num_envs=num_envs, seed=seed, horizon=100)
    obs_dim = env.observation_spec["observation"].shape[-1]
    actor = make_tanh_normal_actor(env.action_spec, in_features=obs_dim, num_cells=(32, 32))
    critic = make_nested_cvar_critic(8, in_features=obs_dim, num_cells=(32, 32))
    # alpha = 0.1: the critic learns CVaR_0.1 of the one-step target, the actor improves it
    loss_module = FiRLNestedLoss(actor, critic, alpha=0.1, entropy_coeff=0.01)
    loss_module.make_value_estimator(gamma=0.99)  # NestedCVaR, the loss's default estimator
    optim = torch.optim.Adam(loss_module.parameters(), lr=3e-4)
    frames = num_envs * steps
    collector = Collector(
        env,
        actor,
        frames_per_batch=frames,
        total_frames=iterations * frames,
        auto_register_policy_transforms=False,  # the actor is a plain MLP: no InitTracker
    )
    rewards = []
    try:
        for i, batch in enumerate(collector):
            for _ in range(2):  # epochs
                with torch.no_grad():
                    loss_module.value_estimator(batch)  # writes the advantage and the targets
                for mb in batch.reshape(-1).split(128):  # minibatches
                    out = loss_module(mb)  # loss_objective, loss_critic, loss_entropy
                    loss = sum(v for k, v in out.items() if k.startswith("loss_"))
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(loss_module.parameters(), 0.5)
                    optim.step()
                    optim.zero_grad()
                    out = out.detach()
            collector.update_policy_weights_()
            rewards.append(float(batch["next", "reward"].mean()))
            print(
                f"iteration {i + 1}: reward {rewards[-1]:+.3f}  "
                f"loss_objective {out['loss_objective'].item():+.4f}  "
                f"loss_critic {out['loss_critic'].item():.4f}"
            )
    finally:
        collector.shutdown()
        env.close(raise_if_closed=False)
    return rewards


if __name__ == "__main__":
    main()
