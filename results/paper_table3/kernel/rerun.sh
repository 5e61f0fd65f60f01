#!/usr/bin/env bash
# Table 2 at 32 seeds with the fit kernel (the default since 2026-12-22), resumable: rerun it
# and it continues where it stopped. From the repository root:
#   bash results/paper_table3/kernel/rerun.sh
set -euo pipefail
here=results/paper_table3/kernel
for preset in paper improved original-code; do
  jaxswarm-sweep "$here/paper_table2_kernel.toml" --seeds 32 --only "$preset-*" \
    --seed-block auto --devices 2 --out "$here/sweep"
done
jaxswarm-sweep --table "$here/sweep" --table-out "$here"   # table3.md, .csv, _tests.csv
python "$here/compare.py" > "$here/compare.md"
