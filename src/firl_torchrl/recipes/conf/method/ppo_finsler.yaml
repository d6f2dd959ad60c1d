# PPO + Finsler: reward = task_reward - cost_coef * F(x, v) (all three terms), scalar critic.
defaults:
  - /loss@loss: ppo     # torchrl.trainers.algorithms.configs.PPOLossConfig
  - /value@value: gae   # torchrl.trainers.algorithms.configs.GAEConfig
  - /transform@finsler: finsler
  - _self_

name: ppo_finsler
critic: scalar
finsler:
  w_energy: ${task.finsler.w_energy}
  w_drift: ${task.finsler.w_drift}
  w_friction: ${task.finsler.w_friction}
  beta: ${task.finsler.beta}
  lam: ${task.finsler.lam}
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
