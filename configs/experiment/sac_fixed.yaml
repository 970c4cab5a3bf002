# @package _global_
# Table 6 baseline: standard SAC (no z) trained on one fixed simulator (the middle of the paper's
# ranges), evaluated on the unseen randomised ones like every method.
defaults:
  - override /algo: sac
variant: sac_fixed
env:
  distribution:
    fixed:                 # a fixed parameter is not drawn, whatever ranges the env config gives
      gravity: 40.0
      stiffness: 750.0
      density_ratio: 0.9
      spoon_shape: [0.2, 0.08, 0.0, 0.15, 0.025]   # the default spoon (width, height, shear, flare, thickness)
evaluation:
  ranges: paper            # evaluate on the env config's own ranges with nothing fixed (train: the training distribution)
