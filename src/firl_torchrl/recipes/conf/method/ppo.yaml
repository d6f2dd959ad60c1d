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
  # bit-equal (tests/test_speed_paths.py); 0.6 ms less forward time per minibatch on this CPU
  # (824 against 1005 ms per 320 minibatches, docs/bench_update_profile.md; issue 11)
  functional: false
  loss_critic_type: l2
value:
  lmbda: ${ppo.lmbda}
