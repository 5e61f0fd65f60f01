#!/usr/bin/env bash
# The headline command with default flags, before (OLD_CHECKOUT) and after (this checkout), back
# to back, nothing else running:
#   results/bench/kernel/measure3.sh OLD_CHECKOUT [OUT]     (OLD_CHECKOUT: the code before)
#   RUNS=1 results/bench/kernel/measure3.sh ...               (first runs only; default RUNS=2)
# The eighteenth session ran it with a worktree of 7d24850 (forward = "folded" by default then;
# measure3.txt), the nineteenth with one of 7659ed9 (the one-row W1 pass; measure4.txt, with a
# third pair of the same two commands appended). The machine lines were added for the nineteenth.
# The twentieth ran it twice against 71d0b8a (measure5.txt); the twenty-first once with RUNS=1
# against 899a538, the code issue 15 was filed against (measure6.txt).
# Each side has its own empty cache folder: run 1 is a first run on the machine (it builds the
# kernel, calibrates the seed block, compiles), run 2 the same command again (all cached).
set -u
old=$1
out=${2:-/tmp/jaxswarm-headline}
mkdir -p "$out"
echo "== start $(date -u +%FT%TZ) $(uptime)"
nproc; grep -m1 "model name" /proc/cpuinfo; grep -c avx512f /proc/cpuinfo | sed "s/^/cpus with avx512f: /"
git log --oneline -1
git -C "$old" log --oneline -1
for run in $(seq 1 "${RUNS:-2}"); do
  for side in after before; do
    echo "== $side run $run $(date -u +%FT%TZ) $(uptime)"
    rm -rf "$out/${side}_$run"
    if [ "$side" = before ]; then path=$old; else path=$PWD; fi
    JAXSWARM_CACHE_DIR="$out/cache_$side" PYTHONPATH="$path" /usr/bin/time -f "%e s wall" \
      jaxswarm-train --map 9x9 --uavs 3 --seeds 64 --quiet --out "$out/${side}_$run" 2>&1 |
      grep -E "forward|seed block|compile time|run time|agent-steps/s|wall"
  done
done
echo "== end $(date -u +%FT%TZ) $(uptime)"
