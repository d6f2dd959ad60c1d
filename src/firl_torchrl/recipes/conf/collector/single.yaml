# one TorchRL Collector in this process (batched envs step as one TensorDict)
frames_per_batch: 2048
total_frames: 1000000
num_workers: 1
backend: direct
