# Distributional PPO, nested CVaR: the nested-CVaR critic and actor of firl (NestedCVaR),
# task reward only (no Finsler shaping). The return-distribution variant of rsl_rl's DPPO is
# one override away: method.critic=quantile value@method.value=cvar_gae method.loss.critic_target=return method.loss.delay_value=false
defaults:
  - /loss@loss: firl_nested   # firl_torchrl.recipes.config.FiRLNestedLossConfig
  - /value@value: nested_cvar # firl_torchrl.recipes.config.NestedCVaRConfig
  - _ppo_base                 # the shared loss/value block
  - _self_

name: dist_ppo
critic: nested
num_quantiles: 16
target_polyak: 0.98
finsler: null
loss:
  # the CVaR level of the loss and of its value estimator (the loss builds it: one place)
  alpha: 0.1
  kappa: 0.0
  critic_target: nested
  entropy_coeff: 0.01
  # a Polyak target critic for the bootstrap V_alpha(x'): without it the Rockafellar-Uryasev
  # target (slope 1/alpha in V_alpha(x') where the VaR atom lags) diverged on
  # DirectionalTerrain, the seeds' terrain (V_alpha -2 per iteration, docs/risk.md)
  delay_value: true
