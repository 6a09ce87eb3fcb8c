#!/usr/bin/env bash
# Real-client check: imports sinmdm's BVH and glTF outputs into Blender (headless) and three.js
# (node) and checks joint count, frame count, frame rate and every joint's world position on
# every frame against sinmdm's own forward kinematics, within 1e-3 × body height.
#
# Usage: bash scripts/clients/check_clients.sh [WORKDIR [EXTRA.bvh ...]]
# EXTRA BVH files (e.g. /work/shared/data/bvh/*/*.bvh) are converted to BVH and GLB and checked
# too; see scripts/clients/README.md for what the clients disagree on with some of them.
# Needs: a built `sinmdm` (cargo build -p sinmdm-cli; or set SINMDM=path), node + `npm install`
# (three), and Blender 3.4 (`apt-get install -y blender`; set BLENDER=path, or SKIP_BLENDER=1 to
# run three.js only). Takes about a minute. Exits non-zero if any check fails.
#
# Outputs checked: `sinmdm convert` of the two shipped clips to BVH and GLB, and `sinmdm
# generate` BVH and GLB from a tiny model trained on the shipped walk loop. The reference is
# `sinmdm inspect FILE --fk-json FILE.fk.json` (BVH: file units and axes; glTF: metres, Y-up).
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/../.." && pwd)
cd "$ROOT"
SINMDM=${SINMDM:-$ROOT/target/debug/sinmdm}
BLENDER=${BLENDER:-blender}
WORK=${1:-$(mktemp -d -t sinmdm-clients-XXXXXX)}
mkdir -p "$WORK"
shift || true

if [ ! -x "$SINMDM" ]; then
  echo "building sinmdm…"
  cargo build -q -p sinmdm-cli
fi
if [ ! -d node_modules/three ]; then
  npm install --no-audit --no-fund >/dev/null
fi

echo "outputs in $WORK"
"$SINMDM" convert data/cmu_12_01_walk.bvh "$WORK/cmu_walk.bvh" 2>/dev/null
"$SINMDM" convert data/cmu_12_01_walk.bvh "$WORK/cmu_walk.glb" 2>/dev/null
"$SINMDM" convert data/quaternius_human-Walk_Loop.bvh "$WORK/quaternius_walk.bvh" 2>/dev/null
"$SINMDM" convert data/quaternius_human-Walk_Loop.bvh "$WORK/quaternius_walk.glb" 2>/dev/null
"$SINMDM" train data/quaternius_human-Walk_Loop.bvh -o "$WORK/tiny.model" --preset tiny --steps 40 --checkpoint-every 0 2>/dev/null
"$SINMDM" generate "$WORK/tiny.model" -o "$WORK/generated.bvh" --seconds 3 --steps 5 --seed 1 2>/dev/null
"$SINMDM" generate "$WORK/tiny.model" -o "$WORK/generated.glb" --seconds 3 --steps 5 --seed 1 2>/dev/null

FILES=("$WORK/cmu_walk.bvh" "$WORK/cmu_walk.glb" "$WORK/quaternius_walk.bvh" "$WORK/quaternius_walk.glb"
  "$WORK/generated.bvh" "$WORK/generated.glb")
for extra in "$@"; do
  name=extra_$(basename "$(dirname "$extra")")_$(basename "$extra" .bvh)
  "$SINMDM" convert "$extra" "$WORK/$name.bvh" 2>/dev/null
  "$SINMDM" convert "$extra" "$WORK/$name.glb" 2>/dev/null
  FILES+=("$WORK/$name.bvh" "$WORK/$name.glb")
done
for f in "${FILES[@]}"; do
  "$SINMDM" inspect "$f" --fk-json "$f.fk.json" 2>/dev/null
done

status=0
node scripts/clients/three_check.mjs "${FILES[@]}" || status=1
if [ "${SKIP_BLENDER:-0}" = 1 ]; then
  echo "blender: skipped (SKIP_BLENDER=1)"
elif ! command -v "$BLENDER" >/dev/null; then
  echo "blender: not installed (apt-get install -y blender), skipped"
  status=1
else
  # Blender prints its own start-up chatter; keep only the checker's lines.
  out=$("$BLENDER" -b --factory-startup --python scripts/clients/blender_check.py -- "${FILES[@]}" 2>&1) && brc=0 || brc=$?
  echo "$out" | grep -E '^(PASS|FAIL|blender: )' || echo "$out" | tail -20
  [ "$brc" = 0 ] || status=1
fi
if [ $status = 0 ]; then echo "all client checks passed"; else echo "client checks FAILED"; fi
exit $status
