# The velocity encoder: a file from recipes/pretrain_encoder.py, or null to pretrain one into the run folder.
path: null
num_fields: 4000           # paper: 80,000 at 128 x 128
epochs: 15
lr: 1.0e-3
env_batch_size: 8
episode_steps: 50
