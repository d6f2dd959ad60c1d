# Collector(backend="ray"): TorchRL's RayCollector (extra `distributed`: pip install
# firl-torchrl[distributed]). backend_options go to RayCollector (e.g. ray_init_config:
# {address: auto} to join a running cluster; see docs/multinode.md).
frames_per_batch: 2048
total_frames: 1000000
num_workers: 2
sync: true
backend: ray
backend_options: {}
