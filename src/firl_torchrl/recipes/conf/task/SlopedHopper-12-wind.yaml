# the stress test: gymnasium Hopper-v5 on a floor tilted by 12 deg, with along-slope gusts
# (mean 0, std 0.125 m g sin(slope) = 4.0 N, tau 0.5 s; firl_torchrl.envs.sloped_gym.stress_wind)
# (firl_torchrl.envs.make_env("SlopedHopper-12-wind", ...); task.env_kwargs are make_env overrides)
id: SlopedHopper-12-wind
num_envs: 8
env_kwargs: {}
# normalise the observation (TorchRL's VecNormV2; statistics saved with the policy, frozen at evaluation)
obs_norm: true
# reward = task_reward - cost_coef * F for the methods that shape the reward
cost_coef: 0.05
finsler: {w_energy: 1.0, w_drift: 1.0, w_friction: 1.0, beta: 1.0, lam: 1.0, grade_gain: 0.0}
fall_penalty: 10.0
eval_num_envs: 50
