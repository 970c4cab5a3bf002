# Sourced by the recipes/cpu_*.sh scripts: strict mode, the repository root, the
# interpreter (PY), the output root (OUT, default runs/cpu) with its logs/ folder, one thread per process.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PY=${PY:-.venv/bin/python}
OUT=${OUT:-runs/cpu}
mkdir -p "$OUT/logs"
export OMP_NUM_THREADS=1
