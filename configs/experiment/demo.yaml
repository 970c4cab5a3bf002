# @package _global_
# The README's main job (make demo): a few minutes on 2 CPU cores. Pretrains a small encoder, trains
# meta-RL SAC briefly on randomised 64^2 simulators, evaluates it beside the scripted baseline
# (4 unseen simulators x 1 trial) and writes a video and the curves. Far too short to learn the task:
# it shows the whole pipeline end to end.
exp_name: demo
env:
  obs_grid: [32, 32]
  distribution:
    resolutions: [64]
algo:
  agent:
    actor_delay: 0           # the default's critic warm-up is longer than the whole run
    actor_cells: [128, 128]
    critic_cells: [128, 128]
    encoder_cells: [128, 128]
encoder:
  num_fields: 600
  epochs: 4
  env_batch_size: 4
train:
  env_batch_size: 4
  total_frames: 2400
  prefill:
    iterations: 1
    demo_scenes: 1
  updates_per_iteration: 100
  compile: false             # its minute of compiling would outweigh what it saves on 600 small updates
  eval_every: 0
evaluation:
  num_simulators: 4
  trials: 1
  batch_size: 4
