# @package _global_
# Seconds-long runs of the 3D configs for the tests: experiment=tiny's sizes on 40x24x16 simulators.
defaults:
  - tiny
  - _self_
env:
  max_steps: 10
  obs_grid: [8, 6, 4]
  distribution:
    resolutions: [40]
    fixed:
      ball_radius: 0.06      # 1.5 cells at 40 cells along x, the smallest ball a grid resolves
encoder:
  episode_steps: 10
train:
  prefill:
    demo_scenes: 0           # the 3D configs start from random actions (no demonstrator)
evaluation:
  transfer: []
video:
  size: 64
