#!/usr/bin/env bash
# One training step and one sampling step of the QnA-UNet, sinmdm against the PyTorch CPU
# baseline (../shared/bench/pytorch_step.py), same shapes, same 2 threads, in one run, the two
# programs alternating so that both see the same machine load. Writes a Markdown table.
#
# Usage: bash bench/step_vs_pytorch.sh [OUT.md]   (default bench/results/step_speed.md)
# Needs: a release build (`cargo build --release -p sinmdm-cli`) and torch
# (`pip install torch`; set PYTHON=path/to/python with torch, default python3).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
cd "$ROOT"
OUT=${1:-bench/results/step_speed.md}
PYTHON=${PYTHON:-python3}
SINMDM=${SINMDM:-$ROOT/target/release/sinmdm}
BASELINE=${BASELINE:-$ROOT/../shared/bench/pytorch_step.py}
ITERS=${ITERS:-5}
[ -x "$SINMDM" ] || { echo "no $SINMDM: cargo build --release -p sinmdm-cli" >&2; exit 1; }
[ -f "$BASELINE" ] || { echo "no $BASELINE (../shared is absent)" >&2; exit 1; }
export RAYON_NUM_THREADS=2 OMP_NUM_THREADS=2

# name batch frames channels width
CONFIGS=(
  "paper 64 128 174 256"
  "fast 16 64 174 128"
)
tmp=$(mktemp -d)
for cfg in "${CONFIGS[@]}"; do
  read -r name b f c w <<<"$cfg"
  args=(--batch "$b" --frames "$f" --channels "$c" --width "$w" --iters "$ITERS" --json)
  "$PYTHON" "$BASELINE" "${args[@]}" --threads 2 >"$tmp/$name.torch.json"
  "$SINMDM" bench step "${args[@]}" >"$tmp/$name.ours.json"
done

{
  echo "# One training step and one sampling step: sinmdm vs PyTorch (CPU)"
  echo
  echo "Hardware: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'); $(uname -sr)."
  echo "Both programs with 2 threads, run alternately in one session ($(date -u +%Y-%m-%d)); median of $ITERS timed iterations after one warm-up."
  echo "Command: \`bash bench/step_vs_pytorch.sh\`. train = forward + backward + AdamW; sample = one denoising forward, batch 1."
  echo
  echo "| config | B | frames | C | width | PyTorch train ms | sinmdm train ms | ratio | PyTorch sample ms (B=1) | sinmdm sample ms (B=1) | ratio |"
  echo "|---|---|---|---|---|---|---|---|---|---|---|"
  for cfg in "${CONFIGS[@]}"; do
    read -r name b f c w <<<"$cfg"
    "$PYTHON" - "$tmp/$name.torch.json" "$tmp/$name.ours.json" "$name" "$b" "$f" "$c" "$w" <<'PY'
import json, sys
t, o = (json.load(open(p)) for p in sys.argv[1:3])
name, b, f, c, w = sys.argv[3:8]
tt, ot = t["train_step_ms"], o["train_step_ms"]
ts, os_ = t["sample_step_ms_b1"], o["sample_step_ms_b1"]
print(f"| {name} | {b} | {f} | {c} | {w} | {tt:.1f} | {ot:.1f} | {ot/tt:.2f} | {ts:.2f} | {os_:.2f} | {os_/ts:.2f} |")
PY
  done
  echo
  echo "Ratio = sinmdm / PyTorch (below 1 is faster)."
} >"$OUT"
cat "$OUT"
rm -rf "$tmp"
