# Whole-trajectory replay, no HER.
her: false
capacity: 2000             # trajectories
