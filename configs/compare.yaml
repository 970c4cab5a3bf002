# recipes/compare.py: one table (Table 6/7 form) and overlaid curves (Figure 9 form) over finished runs.
runs: null                 # {label: run folder}, e.g. {meta-RL: runs/cpu/scoop/meta_sac, SAC: runs/cpu/scoop/sac_random}
curves: [eval/metric, train/metric, train/episode_return]
title: ""
paired_against: scripted   # pair each method with this baseline on the same simulators (null: no paired table)
out: curves.png            # relative to the output folder

hydra:
  run:
    dir: runs/compare/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
