# Targeted scooping: 2 good balls among num_bad bad ones (4, 6, 8 or 10); eq. 9 reward.
name: TargetedScoop2D
num_bad: 4
max_steps: 150
obs_grid: [32, 32]
distribution:
  ranges: null
  fixed: {}
  resolutions: [64]
  solvers: [mpm]
  density_per: ball         # ball: one density ratio per ball; simulator: one per episode
