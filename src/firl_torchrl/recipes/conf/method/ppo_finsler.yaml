# PPO + Finsler: reward = task_reward - cost_coef * F(x, v) (all three terms), scalar critic.
defaults:
  - /loss@loss: ppo     # torchrl.trainers.algorithms.configs.PPOLossConfig
  - /value@value: gae   # torchrl.trainers.algorithms.configs.GAEConfig
  - /transform@finsler: finsler
  - _ppo_base           # the shared loss/value block
  - _self_

name: ppo_finsler
critic: scalar
finsler:
  w_energy: ${task.finsler.w_energy}
  w_drift: ${task.finsler.w_drift}
  w_friction: ${task.finsler.w_friction}
  beta: ${task.finsler.beta}
  lam: ${task.finsler.lam}
  grade_gain: ${oc.select:task.finsler.grade_gain,0.0}
  reward_coef: ${task.cost_coef}
loss:
  loss_type: clip
  # call the actor and critic directly (no parameter TensorDict swapped in per call):
  # bit-equal (tests/test_speed_paths.py); 0.6 ms less forward time per minibatch on this CPU
  # (824 against 1005 ms per 320 minibatches, docs/bench_update_profile.md; issue 11)
  functional: false
  loss_critic_type: l2
value:
  lmbda: ${ppo.lmbda}
