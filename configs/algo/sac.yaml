# Standard SAC (no z): the Table 6 baseline.
defaults:
  - meta_sac
  - _self_
name: sac
use_context: false
