# PPO: TorchRL's ClipPPOLoss + GAE on the task reward, scalar critic.
defaults:
  - /loss@loss: ppo     # torchrl.trainers.algorithms.configs.PPOLossConfig
  - /value@value: gae   # torchrl.trainers.algorithms.configs.GAEConfig
  - _ppo_base           # the shared loss/value block
  - _self_

name: ppo
critic: scalar
finsler: null
loss:
  loss_type: clip
  # call the actor and critic directly (no parameter TensorDict swapped in per call):
  # bit-equal, about 0.8 ms less per minibatch on CPU (issue 11, tests/test_speed_paths.py)
  functional: false
  loss_critic_type: l2
value:
  lmbda: ${ppo.lmbda}
