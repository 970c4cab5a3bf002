# recipes/evaluate.py --config-name sweep_bad_balls: Table 7's sweep, targeted scooping with 4, 6, 8 and
# 10 bad balls, by the protocol (the scripted controller; a trained one observes its own ball count, so
# it is evaluated on its own setting: settings=[bad4] with checkpoints={...}).
defaults:
  - evaluate
  - override env: targeted_scoop2d_paper_density
  - _self_

settings: [bad4, bad6, bad8, bad10]
video: false

hydra:
  run:
    dir: runs/sweep_bad_balls/${now:%Y-%m-%d_%H-%M-%S}
