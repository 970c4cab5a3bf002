#!/usr/bin/env bash
# Every method of Table 6 (scooping: meta-RL, SAC on random simulators, SAC on one fixed simulator,
# scripted) and Table 7 / Figure 9 (targeted scooping with 4 bad balls: meta-RL with HER and the task
# representation, without HER, without the task representation), side by side on one CPU machine.
# docs/results_runs.md gives the per-run commands behind its numbers; this runs all six at one budget.
#
#     bash recipes/cpu_results.sh                 # FRAMES=48000 HOURS=1.6 by default
#     FRAMES=240000 HOURS=2 RUNS="scoop/meta_sac" bash recipes/cpu_results.sh
#     SCRIPTED=0 ...                              # skip the scripted baseline (already measured)
#     EXTRA="train.keep_best=false train.eval_every=10" ...   # more overrides for every run
#
# Every run gets the same frame budget (FRAMES env steps, HOURS as a wall-clock cap), one torch and one
# Taichi thread, and the same pretrained velocity encoder; the six run at once, so on a 2-core machine
# each gets about a third of a core. Each run ends with the protocol at its training setting (20 unseen
# simulators x 3 trials); the scripted baseline runs once per benchmark (in the meta-RL run). Logs go
# to runs/cpu/logs/, run folders to runs/cpu/<benchmark>/<variant>/.
source "$(dirname "$0")/cpu_common.sh"
FRAMES=${FRAMES:-48000}
HOURS=${HOURS:-1.6}
RUNS=${RUNS:-"scoop/meta_sac scoop/sac_random scoop/sac_fixed targeted_scoop/meta_sac targeted_scoop/no_her targeted_scoop/no_task_repr"}
SCRIPTED=${SCRIPTED:-1}   # 1: the meta-RL runs also evaluate the scripted baseline
# one encoder for every run (the velocity fields of 64^2 Scoop2D)
ENCODER=$(pretrained_encoder encoder taichi.num_threads=1)

common=(encoder.path="$ENCODER" torch_threads=1 taichi.num_threads=1 train.total_frames="$FRAMES"
        train.max_wall_hours="$HOURS" train.eval_every=5)
read -r -a extra <<< "${EXTRA:-}"
common+=("${extra[@]}")
for run in $RUNS; do
  bench=${run%%/*}; variant=${run##*/}
  args=("${common[@]}" hydra.run.dir="$OUT/$bench/$variant")
  if [[ $variant == meta_sac ]]; then
    args+=(evaluation.scripted=$([[ $SCRIPTED == 1 ]] && echo true || echo false))
  else
    args+=(experiment="$variant" evaluation.scripted=false)
  fi
  # one training script; the benchmark is its config (configs/scoop.yaml, configs/targeted_scoop.yaml)
  start_training "${bench}_${variant}" --config-name "$bench" "${args[@]}"
done
wait_for_runs
