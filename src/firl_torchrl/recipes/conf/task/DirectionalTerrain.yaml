# the torch-batched point robot on the seeds' terrain: goal uphill, a knoll on the direct line,
# the physical slip hazard (firl_torchrl.envs.seeds_terrain; exact optima: docs/terrain_exact.md)
# (firl_torchrl.envs.make_env("DirectionalTerrain", ...); task.env_kwargs are make_env overrides)
id: DirectionalTerrain
num_envs: 64
env_kwargs: {}
# the discount per 0.05 s step of every method: the lattice's gamma per 0.25 m (0.9975 ** 5) at
# 1 m/s. With the progress weight 3 (the env's default) and cost_coef below, every exact optimum
# beats standing still by a margin of at least half the task optimum's (docs/terrain_exact.md)
gamma: 0.9975
# reward = task_reward - cost_coef * F per step, F a rate: cost_coef = the lattice's 0.18 per
# int F dt times dt = 0.05 s, i.e. 0.009 (docs/tasks.md, "DirectionalTerrain: the seeds' terrain")
cost_coef: 0.009
# the lattice's Finsler cost: w_e = w_d = beta = 1, grade gain 80 on the motion's grade, the
# drift on the climb rate (up_key: null, up = e_z), no friction term (the lattice has none)
finsler: {w_energy: 1.0, w_drift: 1.0, w_friction: 0.0, beta: 1.0, lam: 1.0, grade_gain: 80.0, up_key: null}
# the evaluation's episode cost sum F dt + fall_penalty * fall, as the lattice's
fall_penalty: 30.0
# the shaping methods also pay cost_coef / dt * fall_penalty = 5.4 per fall (FallCost), the lattice's cost_coef * fall_penalty
fall_cost: true
eval_num_envs: 1000
# CPPO (method=cvar_ppo): required CVaR_0.1 of the episode return, about three quarters of a
# success's (30 bonus + 3 x 9 m progress = about 57)
cvar_return_threshold: 43.0
# FiRL's recipe on this task (method=firl reads task.firl; the MuJoCo tasks keep its defaults):
# the entropy bonus 0.03, measured here (docs/risk.md): a correct premium that arrives after the
# policy has settled on a path does not move it, so the policy must keep exploring; one gradient
# norm over actor, V and head, and the premium from the first batch (as the demo was measured)
firl: {entropy_coeff: 0.03, clip_per_group: false, premium_after_event: false}
