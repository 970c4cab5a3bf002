# @package _global_
# Seconds-long runs for the tests: 64^2 simulators, 10-step episodes, small networks.
env:
  max_steps: 10
  obs_grid: [16, 16]
  distribution:
    resolutions: [64]
algo:
  agent:
    actor_delay: 0           # the default's critic warm-up is longer than the whole run
    context_length: 4
    latent_dim: 4
    actor_cells: [32, 32]
    critic_cells: [32, 32]
    encoder_cells: [32, 32]
buffer:
  capacity: 64
encoder:
  num_fields: 64
  epochs: 1
  env_batch_size: 4
  episode_steps: 10
train:
  env_batch_size: 4           # the shapes of the env tests' simulators: Taichi's cache serves both
  total_frames: 160
  prefill:
    iterations: 1
    demo_scenes: 1
  updates_per_iteration: 3
  compile: false              # a minute's compile for 3 updates (tests/training/test_updates.py tests it)
  num_trajectories: 4
  steps_per_trajectory: 2
  eval_every: 2
  eval_simulators: 1
evaluation:
  num_simulators: 1
  trials: 1
  batch_size: 4
video:
  size: 96
