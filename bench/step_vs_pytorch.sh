#!/usr/bin/env bash
# One training step and one sampling step of the QnA-UNet, sinmdm against the PyTorch CPU
# baseline (../shared/bench/pytorch_step.py), same shapes, same 2 threads, in one run. The two
# programs alternate step by step: `sinmdm bench step --baseline-cmd` drives the baseline as a
# step server (bench/pytorch_pair.py: its network and forward loaded from the file, its steps as its main() runs them), so each
# of our steps is compared with the baseline's step next to it in time. On one machine either
# program's step moved by a third within minutes, so runs of ten steps one after the other
# gave round ratios from 0.31 to 0.76 over several sessions.
# Writes a Markdown table.
#
# Usage: bash bench/step_vs_pytorch.sh [OUT.md]   (default bench/results/step_speed.md)
#        PAIRS (default 15) alternating pairs of steps per config, PAUSE_MS (default 100) the
#        pause before each turn, ITERS (default 10) the standalone timings sinmdm also reports
#        (unprepared sampling, peak RSS).
# Needs: a release build (`cargo build --release -p sinmdm-cli`) and torch
# (`pip install torch`; set PYTHON=path/to/python with torch, default python3).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
cd "$ROOT"
OUT=${1:-bench/results/step_speed.md}
PYTHON=${PYTHON:-python3}
SINMDM=${SINMDM:-$ROOT/target/release/sinmdm}
BASELINE=${BASELINE:-$ROOT/../shared/bench/pytorch_step.py}
ITERS=${ITERS:-10}
PAIRS=${PAIRS:-15}
PAUSE_MS=${PAUSE_MS:-100}
[ -x "$SINMDM" ] || { echo "no $SINMDM: cargo build --release -p sinmdm-cli" >&2; exit 1; }
[ -f "$BASELINE" ] || { echo "no $BASELINE (../shared is absent)" >&2; exit 1; }
export RAYON_NUM_THREADS=2 OMP_NUM_THREADS=2

# name batch frames channels width
CONFIGS=(
  "paper 64 128 174 256"
  "fast 16 64 174 128"
)
# The server's command line, each word quoted for the shell that `--baseline-cmd` runs it in.
printf -v server '%q ' "$PYTHON" "$ROOT/bench/pytorch_pair.py" --baseline "$BASELINE"
tmp=$(mktemp -d)
for cfg in "${CONFIGS[@]}"; do
  read -r name b f c w <<<"$cfg"
  "$SINMDM" bench step --batch "$b" --frames "$f" --channels "$c" --width "$w" --iters "$ITERS" \
    --json --pairs "$PAIRS" --pause-ms "$PAUSE_MS" --baseline-cmd "$server" \
    >"$tmp/$name.ours.json"
  "$PYTHON" "$ROOT/bench/torch_gemm.py" $((b * f)) $((3 * w)) "$w" --threads 2 --iters "$ITERS" >"$tmp/$name.torch_gemm.json"
done

{
  echo "# One training step and one sampling step: sinmdm vs PyTorch (CPU)"
  echo
  echo "Hardware: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'); $(uname -sr)."
  echo "PyTorch $("$PYTHON" -c 'import torch; print(torch.__version__)'); sinmdm $(git rev-parse --short HEAD 2>/dev/null || echo '?') (release build, Flex backend with the fused kernels)."
  echo "Both programs with 2 threads, alternating step by step in one run ($(date -u +%Y-%m-%d)): $PAIRS pairs of training steps, then $PAIRS pairs of sampling turns (each the median of $("$PYTHON" -c 'import json, sys; print(json.load(open(sys.argv[1]))["paired"]["sample_turn_steps"])' "$tmp/paper.ours.json") steps), each turn after a $PAUSE_MS ms pause, which program goes first alternating from pair to pair. ms = each program's median over its turns; ratio = the median of the pairs' ratios sinmdm / PyTorch, [first, third quartile], then the range."
  echo "Command: \`PYTHON=python-with-torch bash bench/step_vs_pytorch.sh\` (\`sinmdm bench step --baseline-cmd 'python bench/pytorch_pair.py'\`). train = forward + backward + AdamW; sample = one denoising forward, batch 1: for sinmdm a step of a 100-step respaced run, whose timesteps the sampler prepares once (their conditioning in one batch; that preparation's share of a step is included), and, in the next column, the same forward without the preparation (sinmdm's own median of $ITERS steps, against PyTorch's paired median)."
  echo
  echo "| config | B | frames | C | width | PyTorch train ms | sinmdm train ms | ratio | PyTorch sample ms (B=1) | sinmdm sample ms (B=1) | ratio | sinmdm unprepared ms | ratio | sinmdm train peak RSS MiB | RSS growth over the second half of the steps MiB |"
  echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
  for cfg in "${CONFIGS[@]}"; do
    read -r name b f c w <<<"$cfg"
    "$PYTHON" - "$tmp/$name.ours.json" "$name" "$b" "$f" "$c" "$w" <<'PY'
import json, sys
o = json.load(open(sys.argv[1]))
name, b, f, c, w = sys.argv[2:7]
p = o["paired"]
def ratio(key):
    r = p[key]["ratio"]
    return f"{r['median']:.2f} [{r['q1']:.2f}, {r['q3']:.2f}] ({r['min']:.2f}–{r['max']:.2f})"
tt, ot = p["train"]["baseline_ms"], p["train"]["ours_ms"]
ts, os_ = p["sample"]["baseline_ms"], p["sample"]["ours_ms"]
peak, growth = o.get("train_peak_rss_mib"), o.get("train_rss_growth_mib")
cold = o.get("sample_step_ms_b1_unprepared", os_)
fmt = lambda v: "–" if v is None else f"{v:.0f}"
print(f"| {name} | {b} | {f} | {c} | {w} | {tt:.1f} | {ot:.1f} | {ratio('train')} | {ts:.2f} | {os_:.2f} | {ratio('sample')} | {cold:.2f} | {cold/ts:.2f} | {fmt(peak)} | {fmt(growth)} |")
PY
  done
  echo
  echo "Ratio = sinmdm / PyTorch (below 1 is faster)."
  echo
  echo "## Roofline: how fast could a step be?"
  echo
  echo "A training step is matrix products: \`train GFLOP\` counts them as PyTorch runs them (UNetConfig::train_step_flops,"
  echo "2 FLOPs per multiply-add; elementwise work not counted); \`multiplied\` is what sinmdm's CPU path multiplies,"
  echo "its kernel-3 convolutions in Winograd from 512 rows (F(4, 3): half their products; from 2,048 rows F(6, 3) where it multiplies less: 0.458 at 128 frames) and its QnA key"
  echo "projections folded into the query (C × H instead of C × C per frame; UNetConfig::train_step_flops_multiplied)."
  echo "\`GEMM\` is one large f32 product of the step's dominant shape ([B·F, 3·W] × [3·W, W], a k=3 convolution as"
  echo "a GEMM) in each library, same threads, same run (bench/torch_gemm.py for PyTorch; for sinmdm the fused linear op,"
  echo "the product path of the network's own layers). \`floor\` = multiplied GFLOP at the faster of the two GEMM rates:"
  echo "no implementation of these algorithms that multiplies at that rate beats it."
  echo "\`best possible ratio\` = floor / PyTorch step."
  echo
  echo "| config | train GFLOP | multiplied GFLOP | PyTorch GEMM GFLOP/s | sinmdm GEMM GFLOP/s | PyTorch train GFLOP/s | sinmdm train GFLOP/s | floor ms | best possible ratio |"
  echo "|---|---|---|---|---|---|---|---|---|"
  for cfg in "${CONFIGS[@]}"; do
    read -r name b f c w <<<"$cfg"
    "$PYTHON" - "$tmp/$name.ours.json" "$tmp/$name.torch_gemm.json" "$name" <<'PY'
import json, sys
o, g = (json.load(open(p)) for p in sys.argv[1:3])
name = sys.argv[3]
t = {"train_step_ms": o["paired"]["train"]["baseline_ms"]}
gf = o["train_step_gflop"]
mult = o["train_step_gflop_multiplied"]
peak = max(g["gemm_gflops_per_s"], o["gemm_gflops_per_s"])
floor = mult / peak * 1e3
print(f"| {name} | {gf:.1f} | {mult:.1f} | {g['gemm_gflops_per_s']:.1f} | {o['gemm_gflops_per_s']:.1f} | "
      f"{gf / t['train_step_ms'] * 1e3:.1f} | {gf / o['paired']['train']['ours_ms'] * 1e3:.1f} | {floor:.0f} | {floor / t['train_step_ms']:.2f} |")
PY
  done
} >"$OUT"
cat "$OUT"
rm -rf "$tmp"
