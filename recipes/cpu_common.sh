# Sourced by the recipes/cpu_*.sh scripts: strict mode, the repository root, the
# interpreter (PY), the output root (OUT, default runs/cpu) with its logs/ folder, one thread per process.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PY=${PY:-.venv/bin/python}
OUT=${OUT:-runs/cpu}
mkdir -p "$OUT/logs"
export OMP_NUM_THREADS=1

# The pretrained 3D velocity encoder the 3D recipes share (Table 4's, on Balance3D's random-action fields at
# resolutions 80-120): pretrained into $OUT/encoder3d/ on first use; prints its path.
encoder3d() {
  local encoder=$OUT/encoder3d/velocity_encoder.pt
  if [[ ! -f $encoder ]]; then
    $PY recipes/pretrain_encoder.py env=balance3d encoder=pretrain3d hydra.run.dir="$OUT/encoder3d" \
      > "$OUT/logs/encoder3d.log" 2>&1
  fi
  [[ $encoder == /* ]] || encoder=$PWD/$encoder
  echo "$encoder"
}
