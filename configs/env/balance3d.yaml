# 3D multi-ball balancing (section 5.3): two spouts keep three balls in a cuboid region; eq. 10 reward.
name: Balance3D
max_steps: 1000            # Table 8 counts frames balanced out of 1000 control steps of 0.004 s
obs_grid: [20, 12, 8]      # the velocity observation (a quarter of the 80x48x32 grid per axis)
distribution:
  ranges: null             # null: TRAIN_RANGES_3D (gravity, stiffness, density ratio, jet speed)
  fixed: {}
  resolutions: [80, 100, 120]   # the paper trains meta-RL on 80x48x32 ... 120x72x48
residual: null             # the 2D scoops' residual controller has no 3D counterpart
options:
  cuboid_enabled: true     # the region's faces bounce the balls during training (the paper); off at test
