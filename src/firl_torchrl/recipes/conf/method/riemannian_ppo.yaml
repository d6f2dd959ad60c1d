# Riemannian PPO: reward = task_reward - cost_coef * w_e sqrt(v^T M v), scalar critic.
defaults:
  - /loss@loss: ppo     # torchrl.trainers.algorithms.configs.PPOLossConfig
  - /value@value: gae   # torchrl.trainers.algorithms.configs.GAEConfig
  - /transform@finsler: finsler
  - _self_

name: riemannian_ppo
critic: scalar
# the symmetric (Riemannian) energy term only: no drift, no lateral friction
finsler:
  w_energy: ${task.finsler.w_energy}
  w_drift: 0.0
  w_friction: 0.0
  reward_coef: ${task.cost_coef}
loss:
  loss_type: clip
  clip_epsilon: ${ppo.clip_epsilon}
  entropy_coeff: ${ppo.entropy_coeff}
  critic_coeff: ${ppo.critic_coeff}
  loss_critic_type: l2
  normalize_advantage: ${ppo.normalize_advantage}
value:
  gamma: ${ppo.gamma}
  lmbda: ${ppo.lmbda}
