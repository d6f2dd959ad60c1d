# the torch-batched point robot on the seeds' terrain: goal uphill, a knoll on the direct line,
# the physical slip hazard (firl_torchrl.envs.seeds_terrain; exact optima: docs/terrain_exact.md)
# (firl_torchrl.envs.make_env("DirectionalTerrain", ...); task.env_kwargs are make_env overrides)
id: DirectionalTerrain
num_envs: 64
env_kwargs: {}
# reward = task_reward - cost_coef * F per step, F a rate: cost_coef = the lattice's 0.1 per
# int F dt times dt = 0.05 s, i.e. 0.005 (docs/tasks.md, "DirectionalTerrain: the seeds' terrain")
cost_coef: 0.005
# the lattice's Finsler cost: w_e = w_d = beta = 1, grade gain 80 on the motion's grade, the
# drift on the climb rate (up_key: null, up = e_z), no friction term (the lattice has none)
finsler: {w_energy: 1.0, w_drift: 1.0, w_friction: 0.0, beta: 1.0, lam: 1.0, grade_gain: 80.0, up_key: null}
# the evaluation's episode cost sum F dt + fall_penalty * fall, as the lattice's
fall_penalty: 30.0
# the shaping methods also pay cost_coef / dt * fall_penalty = 3 per fall (FallCost), the lattice's cost_coef * fall_penalty
fall_cost: true
eval_num_envs: 1000
# CPPO (method=cvar_ppo): required CVaR_0.1 of the episode return (a success returns about 40)
cvar_return_threshold: 30.0
