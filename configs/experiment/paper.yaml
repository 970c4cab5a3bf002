# @package _global_
# The paper's own settings, as far as it gives them, for recipes/train.py (and --config-name
# targeted_scoop): sized for a GPU (the paper: about 35 hours of training on one RTX 2080 Ti).
#   python recipes/train.py experiment=paper
#   python recipes/train.py --config-name targeted_scoop experiment=paper
# Each value cites where it comes from; "not given" marks a value the paper does not state (then the
# library's default or the usual SAC value). docs/training.md, "The paper's settings", lists them.
# A reduced-size CPU run of this preset: tests/recipes/test_paper_preset.py.
variant: meta_sac_paper      # the method's label in logs and tables: meta-RL at the paper's settings
taichi:
  arch: cuda                 # the paper runs on one Nvidia RTX 2080 Ti (Table 2, section 5)
env:
  max_steps: 150             # Table 9: number of timesteps per trajectory
  obs_grid: [128, 128]       # Table 3: seven stride-2 convolutions take a 128 x 128 field to 1 x 1 (reading)
  residual: null             # the paper's agent acts on the spoon directly (no residual controller)
  distribution:
    resolutions: [128, 144, 160, 176, 192]   # Table 2 / section 5.1: 128 x 128 ~ 192 x 192 per episode
                                             # (uniformly; the step of 16 cells is not given)
    solvers: [mpm]           # section 5.1: trained on MLS-MPM; WCSPH is a transfer setting (Table 6)
algo:
  agent:                     # Table 5: actor 3 x 300, critic 3 x 300, parameter encoder 3 x 200 (the defaults)
    latent_dim: 20           # not given for z (the library's default)
    context_length: 8        # not given: T tuples of a trajectory feed q(z | b) (the library's default)
    kl_weight: 0.1           # not given: beta of equation 7 (PEARL's value)
    lr: 3.0e-4               # not given (SAC's usual value)
    encoder_lr: 3.0e-4       # not given
    alpha_init: 1.0          # not given (SAC's usual start)
    bc_weight: 0.0           # the paper clones no demonstrations
    zero_mean_init: false    # only meaningful with a residual controller
    actor_delay: 0           # the paper updates critic and actor alternately from the start (section 4.2)
encoder:
  num_fields: 80000          # section 5: "a dataset of 80000 velocity field samples" ...
                             # ... recorded "with uniform random actions" (the pretraining's policy)
  epochs: 20                 # not given
  env_batch_size: 16         # not given (scenes recorded together)
  episode_steps: 150         # not given (Table 9's trajectory length)
  negative_slope: 0.2        # not given: Table 3 names LeakyReLU without its slope
  lr_milestones: [0.7, 0.9]  # not given (the learning rate and its schedule)
  mirror: false              # the paper does not mirror fields
train:
  env_batch_size: 15         # Table 9: number of trajectories per iteration (one per scene)
  total_frames: 4500000      # not given: 2,000 iterations of 15 x 150 ("millions of time steps", section 5)
  simulator_set: 20          # appendix A: "During training, we sample from 20 simulators" (drawn once)
  prefill:
    policy: random           # Algorithm 1 starts from an empty buffer; a uniform random start (iterations not given)
    iterations: 1            # not given: one iteration of uniform random actions
    noise: 0.0               # unused by the random start
    demo_scenes: 0           # no demonstrations
  updates_per_iteration: 2000  # Table 9: number of training steps per iteration
  num_trajectories: 32       # not given: the update batch, 32 trajectories x 8 steps = 256 tuples
  steps_per_trajectory: 8    # not given (with num_trajectories)
  eval_every: 50             # not given (checks on validation simulators, never the protocol's)
  eval_simulators: 20        # not given
  keep_best: false           # not given: the paper reports its trained controller
  check_start: false         # not given
  max_wall_hours: 48.0       # the paper: about 35 hours for a 2D controller (section 5)
evaluation:
  num_simulators: 20         # not given: the protocol's unseen simulators (the library's Table 6 protocol)
  trials: 3                  # not given; section 5: z is first updated over 2 trajectories (a 3rd uses both)
  protocol: continual        # section 4.3: z is continually updated on an unseen simulator
  batch_size: 20             # scenes evaluated together (a GPU takes all 20 simulators at once)
  transfer:                  # Table 6: tested at 512 x 512 (MLS-MPM) and on WCSPH
    - {resolutions: [512]}   # MLS-MPM at 460.8K particles
    - {solvers: [sph]}       # WCSPH, the training ranges (Table 6's SPH row draws narrower ones)
video:
  size: 512                  # the paper's test resolution (Table 6: 512 x 512)
