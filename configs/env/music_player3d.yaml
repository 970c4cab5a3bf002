# The music player (section 5.5): two spouts push three balls onto seven keys in time with a script; eq. 12.
name: MusicPlayer3D
max_steps: null            # null: the env's episode (MUSIC_EPISODE_STEPS control steps of 0.006 s)
obs_grid: [20, 12, 8]
distribution:
  ranges: null
  fixed: {}
  resolutions: [80, 100, 120]
residual: null
options: {}                # training draws random scripts; the shipped melodies are for evaluation only
