# Targeted scooping with the literal reading of the paper's density draw (Table 6: a
# "fluid-to-solid density" ratio of 0.8-1.6 per simulator): one water/ball ratio per
# episode, drawn uniformly in that ratio, shared by every ball (25% of episodes sink all
# balls, 75% float all). The targeted recipe's default. targeted_scoop2d draws ball/water
# 0.625-1.25 per ball (40% of balls sink). See docs/envs.md and docs/results.md.
defaults:
  - targeted_scoop2d
  - _self_

distribution:
  ranges:
    gravity: [10.0, 70.0]
    stiffness: [500.0, 1000.0]
    spoon_shear: [-0.5, 0.5]
    fluid_solid_density: [0.8, 1.6]
  density_per: simulator
