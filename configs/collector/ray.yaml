# TorchRL's RayCollector: num_workers remote workers on a Ray cluster (pip install -e ".[distributed]").
# docs/collectors.md gives the head and worker commands of a real cluster.
kind: ray
num_workers: 2
address: null              # the cluster to join ("auto" on a cluster node, "<head-ip>:6379"); null starts Ray here
cpus_per_worker: 1         # Ray CPUs per worker; the worker's Taichi runtime runs this many threads
gpus_per_worker: 0         # Ray GPUs per worker; a worker with one runs Taichi on taichi.arch (cuda)
ray_options: null          # more RayCollector kwargs: collector.ray_options={ray_init_config: {runtime_env: ...}}
