# CVaR-PPO (CPPO, Ying et al. 2022): PPO with a CVaR constraint on the episode return,
# firl_torchrl.objectives.CVaRPPOLoss, scalar critic, task reward.
defaults:
  - /loss@loss: cvar_ppo   # firl_torchrl.recipes.config.CVaRPPOLossConfig
  - /value@value: gae
  - _ppo_base              # the shared loss/value block
  - _self_

name: cvar_ppo
critic: scalar
finsler: null
# the CPPO constraint reads the episode return (TorchRL's RewardSum in the training env)
episode_return: true
loss:
  alpha: 0.1
  threshold: ${task.cvar_return_threshold}
value:
  lmbda: ${ppo.lmbda}
