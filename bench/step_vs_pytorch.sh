#!/usr/bin/env bash
# One training step and one sampling step of the QnA-UNet, sinmdm against the PyTorch CPU
# baseline (../shared/bench/pytorch_step.py), same shapes, same 2 threads, in one run, the two
# programs alternating ROUNDS times so that both see the same machine load: each round's ratio
# is ours / PyTorch's of that round, and the table gives the rounds' medians and the ratios'
# range (on one machine PyTorch's paper step took 408–638 ms within minutes, ours 214–290).
# Writes a Markdown table.
#
# Usage: bash bench/step_vs_pytorch.sh [OUT.md]   (default bench/results/step_speed.md)
#        ITERS (default 10) timed iterations per program and round, ROUNDS (default 3).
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
ROUNDS=${ROUNDS:-3}
[ -x "$SINMDM" ] || { echo "no $SINMDM: cargo build --release -p sinmdm-cli" >&2; exit 1; }
[ -f "$BASELINE" ] || { echo "no $BASELINE (../shared is absent)" >&2; exit 1; }
export RAYON_NUM_THREADS=2 OMP_NUM_THREADS=2

# name batch frames channels width
CONFIGS=(
  "paper 64 128 174 256"
  "fast 16 64 174 128"
)
tmp=$(mktemp -d)
for round in $(seq "$ROUNDS"); do
  for cfg in "${CONFIGS[@]}"; do
    read -r name b f c w <<<"$cfg"
    args=(--batch "$b" --frames "$f" --channels "$c" --width "$w" --iters "$ITERS" --json)
    "$PYTHON" "$BASELINE" "${args[@]}" --threads 2 >"$tmp/$name.torch.$round.json"
    "$SINMDM" bench step "${args[@]}" >"$tmp/$name.ours.$round.json"
    if [ "$round" = 1 ]; then
      "$PYTHON" "$ROOT/bench/torch_gemm.py" $((b * f)) $((3 * w)) "$w" --threads 2 --iters "$ITERS" >"$tmp/$name.torch_gemm.json"
    fi
  done
done
# Per config, one JSON per program holding each figure's median over the rounds (below) and
# the per-round ratios.
for cfg in "${CONFIGS[@]}"; do
  read -r name _ <<<"$cfg"
  "$PYTHON" - "$tmp" "$name" "$ROUNDS" <<'PY'
import json, statistics, sys
tmp, name, rounds = sys.argv[1], sys.argv[2], int(sys.argv[3])
load = lambda who: [json.load(open(f"{tmp}/{name}.{who}.{r}.json")) for r in range(1, rounds + 1)]
med = lambda runs: {k: statistics.median(r[k] for r in runs) for k, v in runs[0].items()
                    if isinstance(v, (int, float)) and all(r.get(k) is not None for r in runs)}
torch, ours = load("torch"), load("ours")
ratios = {k: [o[k] / t[k] for t, o in zip(torch, ours)] for k in ("train_step_ms", "sample_step_ms_b1")}
json.dump(med(torch), open(f"{tmp}/{name}.torch.json", "w"))
json.dump(dict(med(ours), ratios=ratios), open(f"{tmp}/{name}.ours.json", "w"))
PY
done

{
  echo "# One training step and one sampling step: sinmdm vs PyTorch (CPU)"
  echo
  echo "Hardware: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'); $(uname -sr)."
  echo "PyTorch $("$PYTHON" -c 'import torch; print(torch.__version__)'); sinmdm $(git rev-parse --short HEAD 2>/dev/null || echo '?') (release build, Flex backend with the fused kernels)."
  echo "Both programs with 2 threads, run alternately $ROUNDS times in one session ($(date -u +%Y-%m-%d)), each time the median of $ITERS timed iterations after one warm-up; the table gives the medians over the rounds, train and sample ratio = the median of the rounds' ratios (their range in brackets), the unprepared one that of the medians."
  echo "Command: \`bash bench/step_vs_pytorch.sh\`. train = forward + backward + AdamW; sample = one denoising forward, batch 1: for sinmdm a step of a 100-step respaced run, whose timesteps the sampler prepares once (their conditioning in one batch; that preparation's share of a step is included), and, in the next column, the same forward without the preparation."
  echo
  echo "| config | B | frames | C | width | PyTorch train ms | sinmdm train ms | ratio | PyTorch sample ms (B=1) | sinmdm sample ms (B=1) | ratio | sinmdm unprepared ms | ratio | sinmdm train peak RSS MiB | RSS growth over the second half of the steps MiB |"
  echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
  for cfg in "${CONFIGS[@]}"; do
    read -r name b f c w <<<"$cfg"
    "$PYTHON" - "$tmp/$name.torch.json" "$tmp/$name.ours.json" "$name" "$b" "$f" "$c" "$w" <<'PY'
import json, statistics, sys
t, o = (json.load(open(p)) for p in sys.argv[1:3])
name, b, f, c, w = sys.argv[3:8]
tt, ot = t["train_step_ms"], o["train_step_ms"]
ts, os_ = t["sample_step_ms_b1"], o["sample_step_ms_b1"]
def ratio(key):
    r = o["ratios"][key]
    med = statistics.median(r)
    return f"{med:.2f} [{min(r):.2f}, {max(r):.2f}]" if len(r) > 1 else f"{med:.2f}"
peak, growth = o.get("train_peak_rss_mib"), o.get("train_rss_growth_mib")
cold = o.get("sample_step_ms_b1_unprepared", os_)
fmt = lambda v: "–" if v is None else f"{v:.0f}"
print(f"| {name} | {b} | {f} | {c} | {w} | {tt:.1f} | {ot:.1f} | {ratio('train_step_ms')} | {ts:.2f} | {os_:.2f} | {ratio('sample_step_ms_b1')} | {cold:.2f} | {cold/ts:.2f} | {fmt(peak)} | {fmt(growth)} |")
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
    "$PYTHON" - "$tmp/$name.torch.json" "$tmp/$name.ours.json" "$tmp/$name.torch_gemm.json" "$name" <<'PY'
import json, sys
t, o, g = (json.load(open(p)) for p in sys.argv[1:4])
name = sys.argv[4]
gf = o["train_step_gflop"]
mult = o["train_step_gflop_multiplied"]
peak = max(g["gemm_gflops_per_s"], o["gemm_gflops_per_s"])
floor = mult / peak * 1e3
print(f"| {name} | {gf:.1f} | {mult:.1f} | {g['gemm_gflops_per_s']:.1f} | {o['gemm_gflops_per_s']:.1f} | "
      f"{gf / t['train_step_ms'] * 1e3:.1f} | {o['train_gflops_per_s']:.1f} | {floor:.0f} | {floor / t['train_step_ms']:.2f} |")
PY
  done
} >"$OUT"
cat "$OUT"
rm -rf "$tmp"
