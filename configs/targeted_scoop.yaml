# recipes/targeted_scoop.py: targeted scooping (paper section 5.2, Table 7, Figure 9):
# 2 good balls among env.num_bad bad ones; task representation and trajectory HER on by default.
defaults:
  - scoop
  - override env: targeted_scoop2d
  - override buffer: her
  - _self_

exp_name: targeted_scoop
