# MultiSyncCollector: num_workers processes, each with its own env copy of task.num_envs sims
# (collect, then update; sync: false would overlap them instead, the num_workers then sharing
# task.num_envs sims, see collector/single.yaml)
frames_per_batch: 2048
total_frames: 1000000
num_workers: 2
sync: true
backend: process
