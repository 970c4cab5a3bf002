# @package _global_
# benchmark3d=music_player3d (configs/music_player3d.yaml picks it): the music player (section 5.5).
# Training draws random scripts; the final protocol plays the shipped melodies, which training never sees.
defaults:
  - common3d
  - override /env: music_player3d
  - _self_

exp_name: music_player3d
algo:
  agent:
    obs_keys: [velocity_features, spouts, balls, note_x, note_time, time, target_ball]
train:
  eval_every: 10
evaluation:
  num_simulators: 8
  options:
    melodies: [c_major_scale, frere_jacques, ode_to_joy, twinkle]
  transfer: []
