# recipes/pretrain_encoder.py: the velocity autoencoder (paper 4.1, Table 3) on random-action fields.
defaults:
  - env: scoop2d
  - encoder: pretrain
  - _self_

seed: 0
out: velocity_encoder.pt   # relative to the run folder unless absolute
taichi:
  arch: cpu
  num_threads: null

hydra:
  run:
    dir: runs/pretrain_encoder/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
