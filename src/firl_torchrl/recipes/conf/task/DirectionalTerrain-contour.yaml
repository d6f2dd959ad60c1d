# DirectionalTerrain with its layout fixed as the mean-vs-CVaR test: goal on the start's contour
# line, slip disc on the straight line (exact optima: studies/directional_exact.py)
# (firl_torchrl.envs.make_env("DirectionalTerrain-contour", ...); task.env_kwargs are make_env overrides)
id: DirectionalTerrain-contour
num_envs: 64
env_kwargs: {}
# every method trains on starts spread +-1.5 m per axis (the env's start_noise; evaluation keeps
# the task's +-0.25 m): a restart distribution under which on-policy learning also values the
# paths round the slip disc (docs/risk.md, "Spread training starts")
train_env_kwargs: {start_noise: 1.5}
# reward = task_reward - cost_coef * F for the methods that shape the reward
cost_coef: 0.02
finsler: {w_energy: 1.0, w_drift: 1.0, w_friction: 1.0, beta: 1.0, lam: 1.0, grade_gain: 0.0}
fall_penalty: 10.0
# with true, the shaping methods also pay cost_coef / dt * fall_penalty per fall (FallCost)
fall_cost: false
eval_num_envs: 50
# CPPO (method=cvar_ppo): required CVaR_0.1 of the episode return (a success returns about 9)
cvar_return_threshold: 4.0
# FiRL's recipe on this task (method=firl reads task.firl; the MuJoCo tasks keep its defaults):
# the entropy bonus 0.03, measured here (docs/risk.md): a correct premium that arrives after the
# policy has settled on a path does not move it, so the policy must keep exploring; one gradient
# norm over actor, V and head, and the premium from the first batch (as the demo was measured)
firl: {entropy_coeff: 0.03, clip_per_group: false, premium_after_event: false}
