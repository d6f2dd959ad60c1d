# firl_nested: the one-step nested-CVaR learner (`method=firl` before 2026-12-23; `firl` is now the
# risk-premium learner, firl.yaml). reward = task_reward - cost_coef * F(x, v) (FinslerTransform), the nested-CVaR critic
# (K tail atoms + V_alpha) and actor (NestedCVaR: one-step Rockafellar-Uryasev advantage),
# FiRLNestedLoss (clipped PPO + pinball/least-squares critic). No GAE lambda: it would mix the mean
# of later steps back in (firl_torchrl.objectives.nested). The entropy bonus is the floor the
# CVaR advantage needs (it counts the policy's own noise as risk).
defaults:
  - /loss@loss: firl_nested   # firl_torchrl.recipes.config.FiRLNestedLossConfig
  - /value@value: nested_cvar # firl_torchrl.recipes.config.NestedCVaRConfig
  - /transform@finsler: finsler
  - _ppo_base                 # the shared loss/value block
  - _self_

name: firl_nested
critic: nested
num_quantiles: 16
target_polyak: 0.98
finsler:
  w_energy: ${task.finsler.w_energy}
  w_drift: ${task.finsler.w_drift}
  w_friction: ${task.finsler.w_friction}
  beta: ${task.finsler.beta}
  lam: ${task.finsler.lam}
  grade_gain: ${oc.select:task.finsler.grade_gain,0.0}
  reward_coef: ${task.cost_coef}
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
