# One TorchRL Collector of task.num_envs batched sims (one TensorDict step for all of them).
# sync: true  = collect, then update, in this process (exact on-policy, bit-reproducible);
#       false = worker processes collect the next batch while the learner updates on this one
#               (policy lag one update; firl_torchrl.recipes.overlap, docs/recipes.md);
#       auto  = false for MuJoCo tasks trained for >= 20 iterations, true otherwise
#               (firl_torchrl.recipes.speed.resolve_speed).
#   The default is auto: on stock Hopper-v5, 3 seeds x 300k frames, the overlapped ppo's
#   final return (1078 +- 171) lies within SB3 PPO's seed spread (781..1538), the rule of
#   issue 30 (docs/bench_learning_parity.md, 2026-12-23). sync: true for the exact path.
# num_workers: the overlapped collection's worker processes, which share the task.num_envs
#   sims; auto = the largest divisor of task.num_envs not above (cores - 1), one core being
#   the learner's (1 on a 2-core machine). With sync: true auto is 1 (this process).
frames_per_batch: 2048
total_frames: 1000000
num_workers: auto
sync: auto
backend: direct
