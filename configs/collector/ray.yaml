# torchrl Collector(backend="ray"): workers on a Ray cluster (pip install "ray[default]"; ray start --head ...).
kind: ray
num_workers: 4
ray_options: {}            # passed to the Ray backend, e.g. {ray_init_config: {address: auto}}
