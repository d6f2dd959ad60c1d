# torch-batched point robot crossing a 12 deg slope with a slip zone
# (firl_torchrl.envs.make_env("DirectionalTerrain", ...); task.env_kwargs are make_env overrides)
id: DirectionalTerrain
num_envs: 64
env_kwargs: {}
# reward = task_reward - cost_coef * F for the methods that shape the reward
cost_coef: 0.02
finsler: {w_energy: 1.0, w_drift: 1.0, w_friction: 1.0, beta: 1.0, lam: 1.0, grade_gain: 0.0}
fall_penalty: 10.0
# with true, the shaping methods also pay cost_coef / dt * fall_penalty per fall (FallCost)
fall_cost: false
eval_num_envs: 50
# CPPO (method=cvar_ppo): required CVaR_0.1 of the episode return (a success returns about 9)
cvar_return_threshold: 4.0
