# Sourced by the recipes/cpu_*.sh scripts: strict mode, the repository root, the
# interpreter (PY), the output root (OUT, default runs/cpu) with its logs/ folder, one thread per process.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PY=${PY:-.venv/bin/python}
OUT=${OUT:-runs/cpu}
mkdir -p "$OUT/logs"
export OMP_NUM_THREADS=1

# A pretrained velocity encoder in $OUT/<name>/, pretrained on first use with recipes/pretrain_encoder.py and
# the given overrides (log: $OUT/logs/<name>.log); prints its absolute path. The 3D recipes share
#     pretrained_encoder encoder3d env=balance3d encoder=pretrain3d
# (Table 4's, on Balance3D's random-action fields at resolutions 80-120).
pretrained_encoder() {
  local name=$1 encoder=$OUT/$1/velocity_encoder.pt
  shift
  if [[ ! -f $encoder ]]; then
    $PY recipes/pretrain_encoder.py "$@" hydra.run.dir="$OUT/$name" > "$OUT/logs/$name.log" 2>&1
  fi
  [[ $encoder == /* ]] || encoder=$PWD/$encoder
  echo "$encoder"
}

# recipes/train.py with the given arguments, started in the background with its output in
# $OUT/logs/<name>.log; wait_for_runs waits for every run started so and fails if one did.
RUN_PIDS=()
start_training() {
  local name=$1
  shift
  nohup $PY recipes/train.py "$@" > "$OUT/logs/$name.log" 2>&1 &
  RUN_PIDS+=($!)
  echo "started $name (pid $!)"
}
wait_for_runs() {
  local status=0 pid
  for pid in "${RUN_PIDS[@]}"; do wait "$pid" || status=1; done
  return $status
}
