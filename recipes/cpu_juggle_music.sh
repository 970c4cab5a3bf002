#!/usr/bin/env bash
# Juggle3D (swaps) and MusicPlayer3D (hit rate) on one CPU machine: the paper's meta-RL on random
# simulators and resolutions (80x48x32 ... 120x72x48), the two runs side by side, one core each, with
# the pretrained 3D velocity encoder of recipes/cpu_table8.sh. Each run ends with its protocol beside
# the scripted controller on the same simulators (Juggle3D: 20 simulators of the training distribution;
# MusicPlayer3D: the four shipped melodies, which training never sees), so compare.py pairs them.
#
#     bash recipes/cpu_juggle_music.sh             # HOURS=1 of training each by default
#     HOURS=2 bash recipes/cpu_juggle_music.sh     # the most one run may take
#     BENCHMARKS=music_player3d bash recipes/cpu_juggle_music.sh   # one of the two
#
# Run folders go to runs/cpu/{juggle3d,music_player3d}/meta_sac/, logs to runs/cpu/logs/; then
#     python recipes/compare.py 'runs={meta-RL: runs/cpu/juggle3d/meta_sac}'
source "$(dirname "$0")/cpu_common.sh"
HOURS=${HOURS:-1.0}
ENCODER=$(pretrained_encoder encoder3d env=balance3d encoder=pretrain3d)  # on first use

common=(encoder.path="$ENCODER" torch_threads=1 taichi.num_threads=1 train.max_wall_hours="$HOURS")
read -r -a extra <<< "${EXTRA:-}"
common+=("${extra[@]}")
for bench in ${BENCHMARKS:-juggle3d music_player3d}; do
  start_training "${bench}_meta_sac" --config-name "$bench" "${common[@]}" hydra.run.dir="$OUT/$bench/meta_sac"
done
wait_for_runs
