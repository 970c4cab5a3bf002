#!/usr/bin/env bash
# Table 8 on one CPU machine: meta-RL on random simulators and resolutions (80x48x32 ... 120x72x48)
# against standard SAC on one fixed simulator at 80x48x32, side by side, one core each, with one
# pretrained 3D velocity encoder; each run ends with the protocol at 80x48x32, 120x72x48 and
# 160x96x64 (cuboid faces off), and the meta-RL run also evaluates the scripted controller there,
# on the same simulators, so compare.py pairs all three.
#
#     bash recipes/cpu_table8.sh                   # HOURS=1 of training each by default
#     HOURS=2 bash recipes/cpu_table8.sh           # the issue budget's maximum per run
#     EXTRA="evaluation.num_simulators=20" ...     # more overrides for both runs
#
# Run folders go to runs/cpu/balance3d/<variant>/, logs to runs/cpu/logs/; then
#     python recipes/compare.py 'runs={meta-RL: runs/cpu/balance3d/meta_sac, SAC: runs/cpu/balance3d/sac_fixed}'
source "$(dirname "$0")/cpu_common.sh"
HOURS=${HOURS:-1.0}
ENCODER=$(pretrained_encoder encoder3d env=balance3d encoder=pretrain3d)  # on first use

common=(--config-name balance3d encoder.path="$ENCODER" torch_threads=1 taichi.num_threads=1
        train.max_wall_hours="$HOURS")
read -r -a extra <<< "${EXTRA:-}"
common+=("${extra[@]}")
start_training balance3d_meta_sac "${common[@]}" hydra.run.dir="$OUT/balance3d/meta_sac"
start_training balance3d_sac_fixed "${common[@]}" experiment=sac_fixed3d evaluation.scripted=false \
  hydra.run.dir="$OUT/balance3d/sac_fixed"
wait_for_runs
