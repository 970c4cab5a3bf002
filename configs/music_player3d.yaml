# recipes/train.py --config-name music_player3d: meta-RL SAC on the music player (section 5.5).
# Training draws random scripts; the final protocol plays the shipped melodies, which training never sees.
defaults:
  - scoop
  - override benchmark3d: music_player3d
  - _self_
