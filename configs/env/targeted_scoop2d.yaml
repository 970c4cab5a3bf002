# Targeted scooping: 2 good balls among num_bad bad ones (4, 6, 8 or 10); eq. 9 reward.
# This option draws the density ratio per ball, as Scoop2D does (balls of a scene differ); the
# targeted recipe's default is targeted_scoop2d_paper_density (one ratio per simulator), which
# builds on this file.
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
