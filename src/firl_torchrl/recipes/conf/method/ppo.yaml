# PPO: TorchRL's ClipPPOLoss + GAE on the task reward, scalar critic.
defaults:
  - /loss@loss: ppo     # torchrl.trainers.algorithms.configs.PPOLossConfig
  - /value@value: gae   # torchrl.trainers.algorithms.configs.GAEConfig
  - _self_

name: ppo
critic: scalar
finsler: null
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
