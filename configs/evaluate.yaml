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
  sph: {solvers: [sph]}    # WCSPH at the env's resolution and ranges
  sph_paper:               # Table 6's WCSPH row: about 54K particles, gravity 30-50, density ratio 0.5-1.0
    solvers: [sph]
    resolutions: [216]
    ranges: {gravity: [30.0, 50.0], density_ratio: [0.5, 1.0]}
  # the Table 7 sweep (targeted scooping, scripted controller): --config-name sweep_bad_balls
  bad4: {env: {num_bad: 4}}
  bad6: {env: {num_bad: 6}}
  bad8: {env: {num_bad: 8}}
  bad10: {env: {num_bad: 10}}
options: null              # make_env options over the evaluated envs' own, e.g. {cuboid_enabled: false} (Balance3D)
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
