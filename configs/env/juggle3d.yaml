# 3D multi-ball juggling (section 5.4): two spouts swap two adjacent balls in the air; eq. 11 reward.
name: Juggle3D
max_steps: 200             # Table 10: 200 control steps of 0.004 s
obs_grid: [20, 12, 8]
distribution:
  ranges: null
  fixed: {}
  resolutions: [80, 100, 120]
residual: null
options:
  keep_steps: 200          # Table 10: a target-velocity category is kept 200 control steps
