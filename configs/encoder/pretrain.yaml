# The velocity encoder: a file from recipes/pretrain_encoder.py, or null to pretrain one into the run folder.
# The CPU default explains 0.71 of unseen simulators' 64^2 fields (docs/encoder.md); about 20 minutes on 2 cores.
path: null
num_fields: 24000          # paper: 80,000 at 128 x 128
epochs: 20
lr: 1.0e-3
lr_milestones: [0.7, 0.9]  # the rate drops tenfold after 70% and 90% of the steps
negative_slope: 0.2        # of the LeakyReLU (Table 3 gives none)
mirror: true               # also train on the fields mirrored left to right (the tank's symmetry)
env_batch_size: 8
episode_steps: 50
