#!/bin/bash
# Engine preset at 512², unjittered / ign / blue noise, interleaved, rotated order per round.
cd /work/wt/charts
V=(off ign blue_noise)
ROUNDS=${ROUNDS:-6}
for r in $(seq 1 $ROUNDS); do
  for k in 0 1 2; do
    j=${V[$(( (k + r) % 3 ))]}
    out=$(target/release/vkvol render /tmp/charts/engine_$j.json --size 512x512 --repeat 10 --out /tmp/charts/engine_$j.png 2>&1)
    ms=$(echo "$out" | sed -n 's/.*gpu_ms_median=\([0-9.]*\) samples=\([0-9]*\).*/\1 \2/p')
    steps=$(echo "$out" | grep -i "adaptive steps" | head -1)
    echo "round=$r jitter=$j $ms | $steps | load $(cut -d' ' -f1 /proc/loadavg)"
  done
done
