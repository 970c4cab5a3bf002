# recipes/train.py --config-name juggle3d: meta-RL SAC on 3D multi-ball juggling (section 5.4).
# The metric is swaps completed: the instructed pair within 0.1 m of its new targets before a ball falls.
defaults:
  - scoop
  - override benchmark3d: juggle3d
  - _self_
