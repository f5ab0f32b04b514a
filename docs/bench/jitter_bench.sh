#!/bin/bash
# Engine preset at 512², unjittered / ign / blue noise, interleaved, rotated order per round.
# Run from the repository root after `cargo build --release`, with ../shared/volumes beside it:
#   ROUNDS=6 docs/bench/jitter_bench.sh
set -euo pipefail
V=(off ign blue_noise)
ROUNDS=${ROUNDS:-6}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
volume=$(realpath ../shared/volumes/Engine.pvm)
for j in "${V[@]}"; do
  python3 - "$volume" "$j" "$dir/engine_$j.json" <<'PY'
import json, sys
volume, jitter, out = sys.argv[1:]
scene = json.load(open("scenes/engine.json"))
scene["volume"]["path"] = volume
scene["render"]["jitter"] = False if jitter == "off" else jitter
json.dump(scene, open(out, "w"))
PY
done
for r in $(seq 1 "$ROUNDS"); do
  for k in 0 1 2; do
    j=${V[$(( (k + r) % 3 ))]}
    out=$(target/release/vkvol render "$dir/engine_$j.json" --size 512x512 --repeat 10 --out "$dir/engine_$j.png" 2>&1)
    ms=$(echo "$out" | sed -n 's/.*gpu_ms_median=\([0-9.]*\) samples=\([0-9]*\).*/\1 \2/p')
    steps=$(echo "$out" | grep -i "adaptive steps" | head -1 || true)
    echo "round=$r jitter=$j $ms | $steps | load $(cut -d' ' -f1 /proc/loadavg)"
  done
done
