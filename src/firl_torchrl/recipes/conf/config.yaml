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
  gamma: ${task.gamma}  # the task's discount per env step (task.gamma, 0.99 unless the task sets it)
  lmbda: 0.95
  clip_epsilon: 0.2
  entropy_coeff: 0.0
  # anneal the loss's entropy bonus (ppo.entropy_coeff or the method's own) linearly to
  # entropy_final over the first entropy_anneal_frac of the iterations, then hold it
  # (null: constant)
  entropy_final: null
  entropy_anneal_frac: 1.0
  critic_coeff: 0.25
  normalize_advantage: true
optim:
  lr: 3.0e-4
  eps: 1.0e-5
  max_grad_norm: 0.5
  # torch's fused Adam step (true), the for-loop step (false), or auto (see compile)
  fused: auto
# Speed (docs/recipes.md, "Speed"): compile the minibatch loss with torch.compile (true),
# run it eager (false), or auto: compile, optim.fused and collector.sync=false (overlapped
# collection) for MuJoCo tasks trained for >= 20 iterations, the exact path (eager, for-loop
# Adam, collect-then-update) otherwise, e.g. on DirectionalTerrain and so in the demo; auto
# without a C++ compiler prints one line and stays eager. Every run's config.yaml records
# what auto became.
compile: auto
checkpoint:
  every: 10
