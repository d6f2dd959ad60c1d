# FiRL, the risk-premium learner: reward = task_reward - cost_coef * F(x, v) (FinslerTransform);
# nested CVaR_alpha as GAE(lambda) on r~ = r + kappa(x, a) (RiskPremiumGAE), where kappa <= 0 is
# the closed-form CVaR premium of the termination-event head of the premium critic
# (RiskPremiumCritic: V(x), p(fall | x, a), E[y | x, a, fall], E[y | x, a, no fall]);
# FiRLLoss (clipped PPO + V's least squares + the head's loss). docs/risk.md.
# The one-step nested learner that was `firl` before is `method=firl_nested`.
defaults:
  - /loss@loss: risk_premium   # firl_torchrl.recipes.config.FiRLLossConfig
  - /value@value: premium_gae  # firl_torchrl.recipes.config.RiskPremiumGAEConfig
  - /transform@finsler: finsler
  - _ppo_base                  # the shared loss/value block
  - _self_

name: firl
critic: premium
# the Polyak target critic behind the head's bootstrapped one-step targets: 0.98 per optimiser
# step. method.target_polyak_steps=32 would state it at the demo's 32 steps per iteration (the
# same half-life in iterations at any minibatch count); with clipping per group and the premium
# gate it lost its MuJoCo pilot to the recipe without them (docs/notes/2026-12-25_firl-mujoco-recipe.md)
target_polyak: 0.98
target_polyak_steps: null
# the actor's gradient norm clipped apart from V's and the event head's: the task's (off by
# default, and on the DirectionalTerrain tasks, where the demo was measured)
clip_per_group: ${task.firl.clip_per_group}

finsler:
  w_energy: ${task.finsler.w_energy}
  w_drift: ${task.finsler.w_drift}
  w_friction: ${task.finsler.w_friction}
  beta: ${task.finsler.beta}
  lam: ${task.finsler.lam}
  grade_gain: ${oc.select:task.finsler.grade_gain,0.0}
  reward_coef: ${task.cost_coef}
# the event head (docs/risk.md, "The event head against the exact fall law"): its own classifier
# on [obs, a] plus 64 random Fourier features of the observation at 4 per unit, which resolve
# a 1 m hazard that an MLP on raw positions blurs
event_head:
  net: separate
  fourier_features: 64
  fourier_scale: 4.0
loss:
  # the CVaR level of the loss and of its value estimator (the loss builds it: one place)
  alpha: 0.1
  # the rare event's cross-entropy weighted 10x, prior-corrected (p_hat stays calibrated)
  event_weight: 10.0
  # the entropy bonus is the task's (task.firl.entropy_coeff), ppo's 0 where the task sets none
  # (the MuJoCo tasks: issue 42, docs/notes/2026-12-25_firl-mujoco-recipe.md). The
  # DirectionalTerrain tasks set 0.03: the policy must still explore when the head has learnt
  # the hazard (a correct premium that arrives after the policy has settled on a path does not
  # move it: docs/risk.md). 0.05 was measured there and not adopted: fewer falls on the contour
  # layout, but 2 of 10 DirectionalTerrain seeds stall at the demo budget (0 of 10 at 0.03)
  entropy_coeff: ${task.firl.entropy_coeff}
  delay_value: true
  # the target critic is a plain V-only module beside the networks (FiRLLoss), so the
  # loss calls its networks directly, as ppo_finsler does
  functional: false
  loss_critic_type: l2
value:
  lmbda: ${ppo.lmbda}
  # no premium until the head has seen an event: the task's (off by default, and on the
  # DirectionalTerrain tasks, whose first batch already holds falls)
  premium_after_event: ${task.firl.premium_after_event}
