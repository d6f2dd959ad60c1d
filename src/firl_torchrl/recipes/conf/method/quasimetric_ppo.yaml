# Quasi-metric PPO: TorchRL's ClipPPOLoss + GAE on the task reward, with the critic
# V(x) = b - d(phi(x), g): minus a quasimetric (Quasimetric RL, Wang et al. 2023: an interval
# quasimetric embedding, plus MRN's symmetric Euclidean part) from the state's latent to one
# learned goal latent (the tasks have no goal input). firl_torchrl.modules.quasimetric.
defaults:
  - /loss@loss: ppo     # torchrl.trainers.algorithms.configs.PPOLossConfig
  - /value@value: gae   # torchrl.trainers.algorithms.configs.GAEConfig
  - _ppo_base           # the shared loss/value block
  - _self_

name: quasimetric_ppo
critic: quasimetric
quasimetric:
  components: 16
  dim_per_component: 8
  # the Euclidean part's reals (keeps a gradient where every IQE interval is empty)
  sym_dim: 16
  # b = offset_scale * b_raw: Adam moves b_raw about lr per step, and b must reach the returns
  offset_scale: 1000.0
finsler: null
loss:
  loss_type: clip
  functional: false
  loss_critic_type: l2
value:
  lmbda: ${ppo.lmbda}
