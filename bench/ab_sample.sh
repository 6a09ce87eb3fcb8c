#!/bin/bash
# Alternates two builds of an example that prints "median X ms" (profile_sample), ROUNDS times,
# with 2 rayon threads, and prints each pair's ratio B/A and the median of the ratios: how the
# sampling-step changes in bench/results/fast_preset.md were measured.
#   cargo build --release -p sinmdm-model --example profile_sample
#   cp target/release/examples/profile_sample /tmp/a   # (then change the code, rebuild)
#   bash bench/ab_sample.sh /tmp/a target/release/examples/profile_sample 10 1 128 174 256 300 1
set -euo pipefail
if [ $# -lt 3 ]; then
  echo "usage: $0 BINARY_A BINARY_B ROUNDS [ARGS...]" >&2
  exit 2
fi
A=$1 B=$2 ROUNDS=$3
shift 3
median() { grep -oE "median [0-9.]+" | awk '{print $2}'; }
ratios=()
for i in $(seq 1 "$ROUNDS"); do
  a=$(RAYON_NUM_THREADS=2 "$A" "$@" | median)
  b=$(RAYON_NUM_THREADS=2 "$B" "$@" | median)
  r=$(awk -v a="$a" -v b="$b" 'BEGIN { printf "%.4f", b / a }')
  echo "pair $i: A $a ms  B $b ms  B/A $r"
  ratios+=("$r")
done
printf '%s\n' "${ratios[@]}" | sort -g | awk '{ v[NR] = $1 } END {
  m = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2
  printf "median B/A over %d pairs: %.4f\n", NR, m }'
