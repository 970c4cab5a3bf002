# Whole-trajectory replay with trajectory-level HER (4.4.2, Algorithm 1).
her: true
num_relabels: 4
capacity: 4000
