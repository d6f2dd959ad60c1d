# Distributional PPO: K-quantile critic, CVaR_alpha advantage (CVaRGAE), task reward only.
defaults:
  - /loss@loss: firl       # firl_torchrl.recipes.config.FiRLLossConfig
  - /value@value: cvar_gae # firl_torchrl.recipes.config.CVaRGAEConfig
  - _self_

name: dist_ppo
critic: quantile
num_quantiles: 32
finsler: null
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
