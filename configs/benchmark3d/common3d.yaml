# @package _global_
# What the 3D configs share (benchmark3d/balance3d.yaml, juggle3d.yaml, music_player3d.yaml include it; not a
# benchmark of its own): the loop, logger, checkpoints and protocol of configs/scoop.yaml, with the agent's
# 3D choices and Table 4's encoder on the 3D observation grid. Each benchmark config sets the env,
# what the agent reads and how it is evaluated.
defaults:
  - override /encoder: pretrain3d   # Table 4's encoder on the 3D observation grid
  - _self_

env:
  residual: null                 # configs/scoop.yaml's residual scripted scoop is 2D only
algo:
  task_representation: false     # no good/bad ball labels to order (section 4.4.1 is the scooping tasks')
  agent:
    zero_mean_init: false        # no residual controller to start from
    bc_weight: 0.0               # the paper clones nothing
    actor_delay: 0
buffer:
  capacity: 500                  # trajectories: 500,000 transitions of 1000-step episodes
train:
  env_batch_size: 4              # scenes per iteration, one 1000-step episode each (4,000 frames)
  total_frames: 400000           # the 2-hour wall limit below stops a CPU run first
  max_wall_hours: 2.0
  prefill:
    policy: random               # the paper: uniform random actions first
    iterations: 1
    noise: 0.0
    demo_scenes: 0
  updates_per_iteration: 300
  eval_every: 10
  eval_simulators: 4
  check_start: false
evaluation:
  num_simulators: 10             # the paper: 20 trajectories per resolution
  trials: 1
  batch_size: 4
video:
  size: 256
