# @package _global_
# Table 8's baseline for the 3D configs: standard SAC (no z) on one fixed simulator at 80x48x32 (the
# middle of the training ranges), evaluated on the unseen randomised simulators like meta-RL.
defaults:
  - override /algo: sac
variant: sac_fixed
algo:
  task_representation: false
env:
  distribution:
    resolutions: [80]
    fixed:
      gravity: 10.0
      stiffness: 400.0
      density_ratio: 0.75
      jet_speed: 4.25
evaluation:
  ranges: paper            # the env config's own ranges with nothing fixed
