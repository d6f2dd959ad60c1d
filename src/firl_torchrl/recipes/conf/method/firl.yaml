# FiRL: reward = task_reward - cost_coef * F(x, v) (FinslerTransform), K-quantile critic,
# CVaR_alpha advantage (CVaRGAE) and FiRLLoss (clipped PPO + quantile-Huber critic).
defaults:
  - /loss@loss: firl       # firl_torchrl.recipes.config.FiRLLossConfig
  - /value@value: cvar_gae # firl_torchrl.recipes.config.CVaRGAEConfig
  - /transform@finsler: finsler
  - _self_

name: firl
critic: quantile
num_quantiles: 32
finsler:
  w_energy: ${task.finsler.w_energy}
  w_drift: ${task.finsler.w_drift}
  w_friction: ${task.finsler.w_friction}
  beta: ${task.finsler.beta}
  lam: ${task.finsler.lam}
  reward_coef: ${task.cost_coef}
loss:
  alpha: 0.1
  clip_epsilon: ${ppo.clip_epsilon}
  entropy_coeff: ${ppo.entropy_coeff}
  critic_coeff: ${ppo.critic_coeff}
  normalize_advantage: ${ppo.normalize_advantage}
value:
  gamma: ${ppo.gamma}
  lmbda: ${ppo.lmbda}
  alpha: ${method.loss.alpha}
