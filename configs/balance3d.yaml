# recipes/train.py --config-name balance3d: meta-RL SAC on 3D multi-ball balancing (section 5.3, Table 8).
# configs/benchmark3d/common3d.yaml's loop and agent; evaluated as Table 8: 80x48x32, 120x72x48 and a higher
# resolution, cuboid faces off as at the paper's test.
#   python recipes/train.py --config-name balance3d                         # meta-RL, resolutions 80-120
#   python recipes/train.py --config-name balance3d experiment=sac_fixed3d  # SAC, one simulator at 80
defaults:
  - scoop
  - override benchmark3d: balance3d
  - _self_
