# recipes/train.py --config-name targeted_scoop: targeted scooping (paper section 5.2, Table 7, Figure 9):
# 2 good balls among env.num_bad bad ones; task representation and trajectory HER on by default.
# The env is the paper's density draw read literally (one fluid-to-solid ratio per simulator, shared
# by its balls): good and bad balls are then physically alike, which the task representation's
# reordering assumes (paper 4.4.1). env=targeted_scoop2d draws per ball, as Scoop2D does.
defaults:
  - scoop
  - override env: targeted_scoop2d_paper_density
  - override buffer: her
  - _self_

exp_name: targeted_scoop
