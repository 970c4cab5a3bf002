# recipes/train.py: meta-RL SAC on solid scooping (paper section 5.1, Table 6).
# Groups: env, algo, buffer, collector, logger, encoder; benchmark3d=<name> (configs/<name>.yaml picks it)
# replaces this file's choices for another benchmark; experiment=<name> applies a preset last.
# Defaults are the CPU config: 64^2 MPM simulators (the paper trains at 128-192), a 32x32 observation.
defaults:
  - env: scoop2d
  - algo: meta_sac
  - buffer: trajectory
  - collector: single
  - logger: wandb
  - encoder: pretrain
  - _self_
  - benchmark3d: null      # benchmark3d=<name> (what --config-name <name> picks): a 3D benchmark's sections
  - experiment: null

env:
  residual:                # CPU default: the agent corrects the scripted controller (residual RL; null: the paper)
    base: scripted
    scale: 0.01            # the correction's size, as a fraction of the action range's half-width (tiny:
                           # corrections only lost balls in 2-hour runs; the choice below is what learns)
    observe_base: true     # the agent also reads the scripted action (its phase is otherwise hidden)
    choose_target: true    # a 4th action component picks which ball the scripted scoop goes for (true/rank:
                           # a rank among the good balls; position: a place in the pool, task-blind, so HER is exact)
algo:
  agent:
    zero_mean_init: true   # the actor's mean starts at 0: with env.residual the untrained controller is the scripted one
    bc_weight: 0.0         # no cloning: the noisy demonstrations' mean choice is the scripted one, and cloning held it there
    actor_delay: 2400      # critic-only updates first (8 iterations), so the actor follows a trained critic

exp_name: scoop
variant: meta_sac           # which method (experiment presets set it: sac_random, sac_fixed, no_her, ...)
seed: 0
torch_threads: null        # null: torch's default; 1 makes a run bit-reproducible
taichi:
  arch: cpu                # cuda on a GPU machine
  num_threads: null        # null: all cores
resume: true               # continue from <run dir>/checkpoint.pt when it exists

train:
  env_batch_size: 8        # scenes simulated together; one episode each per iteration
  total_frames: 400000     # env steps over all scenes (each iteration collects env_batch_size x max_steps)
  simulator_set: null      # null: a fresh simulator every episode; N: one of N drawn once (the paper: 20)
  prefill:                 # the first iterations' behaviour policy, which fills the buffer
    policy: scripted       # scripted: the scripted controller + noise (demonstrations; with env.residual, the
                           # zero correction + noise); random: uniform actions (the paper)
    iterations: 4
    noise: 0.5             # scripted: std of the Gaussian noise on the agent's action (span [-1, 1]; with
                           # env.residual, 0.5 x scale 0.01 on the corrections, and the target choice)
    demo_scenes: 2         # scripted: scenes per batch the demonstrator keeps acting in afterwards
  updates_per_iteration: 300
  num_trajectories: 32     # trajectories per update batch (M) ...
  steps_per_trajectory: 8  # ... times steps from each (L): 256 tuples
  eval_every: 15           # iterations between short evaluations (0: only at the end)
  eval_simulators: 32      # validation simulators x 1 trial per check
  eval_seed: 2024          # the checks' simulators (must differ from evaluation.seed: no test-set selection)
  keep_best: true          # the final protocol evaluates the best-checked controller (best.pt), not the last
  check_start: true        # also check the untrained controller (frame 0); with keep_best a kept one must beat it
  checkpoint_every: 1      # iterations between checkpoints
  max_wall_hours: 1.0      # stop (checkpointed, resumable) after this long
  compile: true            # the updates' losses by torch.compile: a third less time per update on 2 CPU cores,
                           # after a compile of about a minute at the first update (docs/performance.md)

evaluation:                # the final protocol (paper Tables 6/7): unseen simulators x trials
  num_simulators: 20
  trials: 3
  seed: 12345
  batch_size: 4
  protocol: continual      # continual: a simulator's trials in turn, z carried over (the paper); episode: fresh z each
  scripted: true           # also run the scripted baseline (false in a sweep's other runs)
  ranges: train            # train: the training distribution; paper: the paper's ranges (for sac_fixed)
  options: null            # make_env options of the evaluation envs over env.options (Balance3D: no cuboid faces)
  transfer: []             # extra settings, e.g. [{resolutions: [512]}, {solvers: [sph]}]

video:
  enabled: true
  size: 320
  fps: 30

hydra:
  run:
    dir: runs/${exp_name}/${variant}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
