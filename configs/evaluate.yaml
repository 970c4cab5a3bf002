# recipes/evaluate.py: the paper's protocol for a trained checkpoint and/or the scripted baseline,
# at the training setting and at transfer settings (512^2, SPH). Writes results.md and results.json.
defaults:
  - env: scoop2d
  - _self_

checkpoints: null           # {label: path}, e.g. {meta-RL: runs/scoop/meta_sac/X/checkpoint.pt}
scripted: true             # also evaluate the scripted baseline
num_simulators: 20
trials: 3
seed: 12345
batch_size: 4
protocol: continual        # continual: a simulator's trials in turn, z carried over (the paper); episode: fresh z each
settings: [train, res512, sph]   # which of `setting_overrides` to run (a list: an override replaces it)
setting_overrides:         # name -> distribution overrides of the checkpoint's (or env's) own
  train: {}
  res512: {resolutions: [512]}
  sph: {solvers: [sph]}
video: true
progress: true             # print "[evaluate] label: done/total episodes" after each batch
taichi:
  arch: cpu
  num_threads: null

hydra:
  run:
    dir: runs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
