#!/usr/bin/env bash
# Issue 15's measurements of the fit kernel, run with nothing else on the machine:
#   results/bench/kernel/measure.sh [OUT]        (default OUT: /tmp/jaxswarm-kernel)
# 1. the quick bench's learner cases (default and kernel, each timed in turn with the plain
#    reference); 2. the headline command twice per forward value, back to back, from an empty
#    cache folder (the first run calibrates the seed block; with jax's persistent compilation
#    cache, since 2026-12-22, the second also loads its compiled programs).
# headline.txt holds this script's output of 2026-12-22 (before the compilation cache),
# measure2.txt the headline part again with it.
set -u
out=${1:-/tmp/jaxswarm-kernel}
mkdir -p "$out"
export JAXSWARM_CACHE_DIR="$out/cache"  # the kernel build, the calibration, compiled programs
echo "== start $(date -u +%FT%TZ) $(uptime)"
git log --oneline -1
echo "== bench quick"
jaxswarm-bench --quick --cases peak,learner --out "$out/bench"
for fwd in folded kernel; do
  for run in 1 2; do
    echo "== headline run $run forward=$fwd $(date -u +%FT%TZ) $(uptime)"
    rm -rf "$out/head_${fwd}_$run"
    /usr/bin/time -f "%e s wall" jaxswarm-train --map 9x9 --uavs 3 --seeds 64 \
      --set forward="$fwd" --quiet --out "$out/head_${fwd}_$run"
  done
done
echo "== end $(date -u +%FT%TZ) $(uptime)"
