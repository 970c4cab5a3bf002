# @package _global_
# Figure 9 ablation: no hindsight experience replay (same buffer size, no relabelled trajectories).
variant: no_her
buffer:
  her: false
