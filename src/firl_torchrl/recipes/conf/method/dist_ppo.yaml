# Distributional PPO, nested CVaR: the nested-CVaR critic and actor of firl (NestedCVaR),
# task reward only (no Finsler shaping). The return-distribution variant of rsl_rl's DPPO is
# one override away: method.critic=quantile method/value=cvar_gae method.loss.critic_target=return
defaults:
  - /loss@loss: firl          # firl_torchrl.recipes.config.FiRLLossConfig
  - /value@value: nested_cvar # firl_torchrl.recipes.config.NestedCVaRConfig
  - _ppo_base                 # the shared loss/value block
  - _self_

name: dist_ppo
critic: nested
num_quantiles: 16
finsler: null
loss:
  alpha: 0.1
  kappa: 0.0
  critic_target: nested
  entropy_coeff: 0.01
value:
  alpha: ${method.loss.alpha}
