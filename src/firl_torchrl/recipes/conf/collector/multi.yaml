# MultiSyncCollector: num_workers processes, each with its own env copy
frames_per_batch: 2048
total_frames: 1000000
num_workers: 2
backend: process
