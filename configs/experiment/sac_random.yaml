# @package _global_
# Table 6 baseline: standard SAC (no z) trained on randomised simulators.
defaults:
  - override /algo: sac
variant: sac_random
