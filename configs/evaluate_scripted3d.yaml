# recipes/evaluate_scripted3d.py: the hand-designed 3D controllers against zero flux, paired on the same
# unseen simulators, per resolution (Table 8's form for Balance3D; swaps for Juggle3D; hit rate for
# MusicPlayer3D). Writes results.md and results.json.
benchmark: Balance3D        # Balance3D | Juggle3D | MusicPlayer3D
env: {}                     # options of torchrl_fluid.make_env, e.g. {max_steps: 500} or {melodies: [twinkle]}
policies: [scripted, zero_flux]
resolutions: [80, 120, 160] # one evaluation per resolution (80 = 80x48x32 cells)
num_simulators: 10          # unseen simulators per resolution (the paper: 20 trajectories)
trials: 1
seed: 12345
batch_size: 4
video: false                # one MP4 per policy and resolution
progress: true
taichi:
  arch: cpu
  num_threads: null

hydra:
  run:
    dir: runs/evaluate_scripted3d/${benchmark}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
