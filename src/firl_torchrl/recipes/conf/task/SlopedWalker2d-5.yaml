# gymnasium Walker2d-v5 on a floor tilted by 5 deg
# (firl_torchrl.envs.make_env("SlopedWalker2d-5", ...); task.env_kwargs are make_env overrides)
id: SlopedWalker2d-5
num_envs: 8
env_kwargs: {}
# normalise the observation (TorchRL's VecNormV2; statistics saved with the policy, frozen at evaluation)
obs_norm: true
# the methods that shape the reward: reward = task_reward - c * F, with c held so that the
# shaping is cost_fraction of the task reward's running scale (cost_rule: auto; issue 42 item 4,
# docs/notes/2026-12-25_auto-shaping.md); cost_coef weighs the reports' scoring objective
# (and is the coefficient under cost_rule: fixed)
cost_coef: 0.05
cost_rule: auto
cost_fraction: 0.2
finsler: {w_energy: 1.0, w_drift: 1.0, w_friction: 1.0, beta: 1.0, lam: 1.0, grade_gain: 0.0}
fall_penalty: 10.0
eval_num_envs: 50
