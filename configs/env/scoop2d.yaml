# Solid scooping: 5 balls; eq. 8 reward; 150 control steps.
name: Scoop2D
num_balls: 5
max_steps: 150
obs_grid: [32, 32]         # the velocity observation (paper: 128 x 128)
distribution:
  ranges: null             # null: the paper's training ranges (gravity, stiffness, density ratio, spoon shear)
  fixed: {}
  resolutions: [64]        # paper: 128-192 for training
  solvers: [mpm]
  density_per: ball         # ball: one density ratio per ball; simulator: one per episode
