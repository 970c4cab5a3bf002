# @package _global_
# benchmark3d=balance3d (configs/balance3d.yaml picks it): 3D multi-ball balancing (section 5.3, Table 8).
# configs/benchmark3d/common3d.yaml's loop and agent; evaluated as Table 8: 80x48x32, 120x72x48 and a higher
# resolution, cuboid faces off as at the paper's test.
#   python recipes/train.py --config-name balance3d                         # meta-RL, resolutions 80-120
#   python recipes/train.py --config-name balance3d experiment=sac_fixed3d  # SAC, one simulator at 80
defaults:
  - common3d
  - override /env: balance3d
  - _self_

exp_name: balance3d
algo:
  agent:
    obs_keys: [velocity_features, spouts, balls, ball_target]
evaluation:
  options:
    cuboid_enabled: false        # the paper removes the faces at test
  transfer:                      # Table 8's resolutions (400x240x160 is out of a CPU's reach; 160 stands in)
    - {resolutions: [80]}
    - {resolutions: [120]}
    - {resolutions: [160]}
