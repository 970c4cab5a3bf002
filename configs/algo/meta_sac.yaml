# SAC with the parameter encoder q(z | tuples) (paper 4.2-4.3); Table 5 widths.
name: meta_sac
use_context: true
task_representation: true  # good balls first (4.4.1)
agent:
  latent_dim: 20
  context_length: 8
  actor_cells: [300, 300, 300]
  critic_cells: [300, 300, 300]
  encoder_cells: [200, 200, 200]
  kl_weight: 0.1
  gamma: 0.99
  tau: 0.005
  lr: 3.0e-4
  encoder_lr: 3.0e-4
  alpha_init: 0.1          # CPU default (SAC's usual 1.0 keeps a 2-hour run near-uniform for ~30 iterations)
  bc_weight: 5.0           # CPU default: cloning of the demonstrations beside the SAC actor loss (0: the paper);
                           # with env.residual it pulls the correction toward zero (the scripted controller)
  bc_filter: false         # true: only where Q(s, a_demo) > Q(s, pi(s)) (Nair et al. 2018's Q-filter)
  actor_delay: 0           # updates that train only the critic before the actor and alpha move (critic warm-up)
