# @package _global_
# benchmark3d=juggle3d (configs/juggle3d.yaml picks it): 3D multi-ball juggling (section 5.4).
# The metric is swaps completed: the instructed pair within 0.1 m of its new targets before a ball falls.
defaults:
  - common3d
  - override /env: juggle3d
  - _self_

exp_name: juggle3d
algo:
  agent:
    obs_keys: [velocity_features, spouts, balls, ball_target, target_velocity]
train:
  env_batch_size: 4              # 200-step episodes: 800 frames per iteration
  eval_every: 20
evaluation:
  num_simulators: 20
  transfer: []                   # evaluated on the training distribution (80-120)
