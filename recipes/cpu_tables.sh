#!/usr/bin/env bash
# After recipes/cpu_results.sh: the transfer settings of Table 6 (512^2 MPM and SPH, zero-shot) and the
# two comparison tables with their curves.
#
#     bash recipes/cpu_tables.sh                      # TRANSFER_SIMS=2 TRANSFER_TRIALS=1 by default
#     TRANSFER_SIMS=20 TRANSFER_TRIALS=3 bash recipes/cpu_tables.sh   # the full protocol (hours at 512^2 on CPU)
#     STAGES=transfer bash recipes/cpu_tables.sh      # only the transfer evaluations (needs the final checkpoints)
#
# A 512^2 step costs far more than a 64^2 one, so on 2 CPU cores the transfer settings run on fewer unseen
# simulators than the training setting's 20 x 3; the tables print the simulators x trials of every row.
# Writes runs/cpu/transfer/<method><TAG>/ (evaluate.py folders), runs/cpu/table6/ and runs/cpu/table7/
# (compare.md and curves.png).
source "$(dirname "$0")/cpu_common.sh"
SIMS=${TRANSFER_SIMS:-2}
TRIALS=${TRANSFER_TRIALS:-1}
METHODS=${TRANSFER_METHODS:-"meta_sac sac_random sac_fixed"}
STAGES=${STAGES:-"transfer tables"}
SETTINGS=${TRANSFER_SETTINGS:-res512,sph}   # any of res512, res256, sph
SCRIPTED=${TRANSFER_SCRIPTED:-1}   # 0: skip the scripted baseline's transfer evaluation

# the paper's ranges at every setting (sac_fixed was trained on one simulator; the others on these ranges)
transfer=(settings=[$SETTINGS] num_simulators="$SIMS" trials="$TRIALS" batch_size="$SIMS" video=false
          taichi.num_threads=1
          "++setting_overrides.res512={resolutions: [512], ranges: null, fixed: {}}"
          "++setting_overrides.res256={resolutions: [256], ranges: null, fixed: {}}"
          "++setting_overrides.sph={solvers: [sph], ranges: null, fixed: {}}")
if [[ $STAGES == *transfer* ]]; then
  pids=()
  for m in $METHODS; do
    $PY recipes/evaluate.py "checkpoints={$m: $OUT/scoop/$m/checkpoint.pt}" scripted=false "${transfer[@]}" \
      hydra.run.dir="$OUT/transfer/$m${TAG:-}" > "$OUT/logs/transfer_$m${TAG:-}.log" 2>&1 &
    pids+=($!)
  done
  if [[ $SCRIPTED == 1 ]]; then
    $PY recipes/evaluate.py scripted=true "${transfer[@]}" hydra.run.dir="$OUT/transfer/scripted${TAG:-}" \
      > "$OUT/logs/transfer_scripted${TAG:-}.log" 2>&1 &
    pids+=($!)
  fi
  for pid in "${pids[@]}"; do wait "$pid"; done
fi
[[ $STAGES == *tables* ]] || exit 0

runs6="{meta-RL: $OUT/scoop/meta_sac, SAC random simulators: $OUT/scoop/sac_random, SAC fixed simulator: $OUT/scoop/sac_fixed"
for m in $METHODS scripted; do
  for d in "$OUT/transfer/$m"*; do [[ -f $d/results.json ]] && runs6+=", ${d##*/} transfer: $d"; done
done
$PY recipes/compare.py "runs=$runs6}" "title='Scoop2D (Table 6 form)'" hydra.run.dir="$OUT/table6"
$PY recipes/compare.py \
  "runs={HER + task repr: $OUT/targeted_scoop/meta_sac, no HER: $OUT/targeted_scoop/no_her, no task repr: $OUT/targeted_scoop/no_task_repr}" \
  "curves=[eval/metric,train/metric,train/episode_return,train/relabeled]" \
  "title='TargetedScoop2D, 4 bad balls (Table 7 / Figure 9 form)'" hydra.run.dir="$OUT/table7"
