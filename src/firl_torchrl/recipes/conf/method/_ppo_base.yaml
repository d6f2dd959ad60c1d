# The block every method recipe shares (not a method: a name starting with `_` is not listed
# and not selectable as `method=`). A method lists it in its defaults after its /loss and
# /value nodes (`- _ppo_base`, then `- _self_`) and keeps only what differs: the clipped-PPO
# arguments of the loss and the discount of the value estimator come from the `ppo` section.
loss:
  clip_epsilon: ${ppo.clip_epsilon}
  entropy_coeff: ${ppo.entropy_coeff}
  critic_coeff: ${ppo.critic_coeff}
  normalize_advantage: ${ppo.normalize_advantage}
value:
  gamma: ${ppo.gamma}
