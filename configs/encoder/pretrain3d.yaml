# Table 4's velocity encoder on the 3D observation grid (20x12x8 x 3 components): a file from
#   python recipes/pretrain_encoder.py env=balance3d encoder=pretrain3d
# or null to pretrain one into the run folder (the 3D training configs' default).
path: null
num_fields: 6000           # random-action fields of the env's simulators (resolutions 80-120)
epochs: 20
lr: 1.0e-3
lr_milestones: [0.7, 0.9]  # the rate drops tenfold after 70% and 90% of the steps
negative_slope: 0.2        # of the LeakyReLU (Table 4 gives none)
mirror: false              # mirroring is 2D only
env_batch_size: 4
episode_steps: 100         # 0.4 s of Balance3D: the jets reach the balls and the water falls back
