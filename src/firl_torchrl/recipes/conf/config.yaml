# firl-torchrl training recipe: `firl train method=<m> task=<t> [key=value ...]`.
# Groups: method (ppo, ppo_finsler, riemannian_ppo, dist_ppo, cvar_ppo, quasimetric_ppo, firl),
# task (every id of firl_torchrl.envs.list_tasks()), collector (single, multi, ray), logger (TorchRL's own
# ConfigStore nodes: csv = CSVLoggerConfig (default), wandb = WandbLoggerConfig, tensorboard).
# The schema (every key and its type) is firl_torchrl.recipes.config.TrainConfig.
defaults:
  - firl_train_schema
  - method: ppo
  - task: DirectionalTerrain
  - collector: single
  - logger: csv
  - _self_

seed: 0
logger:
  exp_name: ${method.name}-${task.id}-seed${seed}
device: cpu
torch_threads: 1
# TorchRL's PPO MuJoCo recipe
ppo:
  epochs: 10
  mini_batch_size: 64
  gamma: 0.99
  lmbda: 0.95
  clip_epsilon: 0.2
  entropy_coeff: 0.0
  critic_coeff: 0.25
  normalize_advantage: true
optim:
  lr: 3.0e-4
  eps: 1.0e-5
  max_grad_norm: 0.5
checkpoint:
  every: 10
