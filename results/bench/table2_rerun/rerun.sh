#!/usr/bin/env bash
# issue 15: re-run one map of Table 2 (the improved preset's 5x5 rows, made on this AMD EPYC on 2026-12-17)
cd "$(dirname "$0")/../../.."   # the repository root
OUT=results/bench/table2_rerun
for b in 1 16; do
  date; uptime
  /usr/bin/time -v jaxswarm-sweep sweeps/paper_table2.toml --seeds 32 --only 'improved-5x5-*' \
      --seed-block $b --out $OUT/block$b --quiet 2> $OUT/time_block$b.txt
  echo "block $b rc=$?"; date; uptime
done
