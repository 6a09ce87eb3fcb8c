#!/usr/bin/env bash
# Steps-vs-quality curve of the samplers for one model: `sinmdm eval MODEL --gt CLIP` with DDIM
# (η = 0) at K = 10, 25, 50, 100 respaced steps, respaced ancestral DDPM at 50, 100, 250 and the
# full 1000-step DDPM, SDE-DPM-Solver++(2M) at 10, 25, 50, 100, same seeds and
# sample count, plus the sampling time of each. Writes a Markdown table of the means over the seeds
# (one seed moves periodicity by ±0.09: use several).
#
# Usage: bash bench/sampling_curve.sh MODEL CLIP.bvh [OUT.md]
#        (default OUT: bench/results/sampling_curve.md; SAMPLES=10, SEEDS="10 11 12" by default)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
MODEL=$1
CLIP=$2
OUT=${3:-$ROOT/bench/results/sampling_curve.md}
SINMDM=${SINMDM:-$ROOT/target/release/sinmdm}
SAMPLES=${SAMPLES:-10}
SEEDS=${SEEDS:-10 11 12}
[ -x "$SINMDM" ] || { echo "no $SINMDM: cargo build --release -p sinmdm-cli" >&2; exit 1; }
tmp=$(mktemp -d)
RUNS=("ddim 10" "ddim 25" "ddim 50" "ddim 100" "ddpm 50" "ddpm 100" "ddpm 250" "ddpm 1000"
  "dpm2m-sde 10" "dpm2m-sde 25" "dpm2m-sde 50" "dpm2m-sde 100")
for run in "${RUNS[@]}"; do
  read -r sampler steps <<<"$run"
  for seed in $SEEDS; do
    start=$(date +%s.%N)
    "$SINMDM" eval "$MODEL" --gt "$CLIP" --samples "$SAMPLES" --sampler "$sampler" --steps "$steps" \
      --seed "$seed" --json >"$tmp/$sampler$steps.$seed.json" 2>/dev/null
    end=$(date +%s.%N)
    python3 -c "print($end - $start)" >"$tmp/$sampler$steps.$seed.secs"
  done
done
{
  echo "# Sampler steps vs quality"
  echo
  echo "Model \`$(basename "$MODEL")\`, ground truth \`$(basename "$CLIP")\`, $SAMPLES samples of 2× the clip per seed, mean over seeds $SEEDS;"
  echo "\`bash bench/sampling_curve.sh MODEL CLIP\` ($(date -u +%Y-%m-%d), $(nproc) cores). Wall = one whole eval command (sampling dominates), mean over the seeds."
  echo
  echo "| sampler | steps | NF ↓ | cov@0.5 ↑ | periodicity ↑ | at period ↑ | range ratio | jitter ratio | GD | LD | coverage % | eval wall s |"
  echo "|---|---|---|---|---|---|---|---|---|---|---|---|"
  for run in "${RUNS[@]}"; do
    read -r sampler steps <<<"$run"
    python3 - "$tmp" "$sampler" "$steps" <<'PY'
import glob, json, statistics, sys
tmp, sampler, steps = sys.argv[1:4]
runs = [json.load(open(f)) for f in sorted(glob.glob(f"{tmp}/{sampler}{steps}.*.json"))]
secs = [float(open(f).read()) for f in glob.glob(f"{tmp}/{sampler}{steps}.*.secs")]
m = lambda k: statistics.mean(j[k]["mean"] for j in runs)
print(f"| {sampler} | {steps} | {m('nearest_frame'):.3f} | {m('coverage_0.5'):.1f} | {m('periodicity'):.3f} | "
      f"{m('periodicity_at_period'):.3f} | {m('range_ratio'):.3f} | {m('jitter_ratio'):.3f} | {m('global_diversity'):.3f} | "
      f"{m('local_diversity'):.3f} | {m('coverage'):.1f} | {statistics.mean(secs):.1f} |")
PY
  done
} >"$OUT"
cat "$OUT"
rm -rf "$tmp"
