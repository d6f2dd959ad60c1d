# Riemannian PPO: reward = task_reward - cost_coef * w_e sqrt(v^T M v), scalar critic.
defaults:
  - /loss@loss: ppo     # torchrl.trainers.algorithms.configs.PPOLossConfig
  - /value@value: gae   # torchrl.trainers.algorithms.configs.GAEConfig
  - /transform@finsler: finsler
  - _ppo_base           # the shared loss/value block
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
  loss_critic_type: l2
value:
  lmbda: ${ppo.lmbda}
