#!/usr/bin/env bash
# Issue 14's re-runs, resumable: run from the repository root (or from a worktree of the same
# commit, with OUT pointing at the checkout's results). Each preset's experiments from before
# issue 14 are removed once (marked by a .cleared-<preset> file, git-ignored); after that every
# call skips the experiments that are done, so a killed run is simply started again.
#   bash results/paper_table3/rerun_issue14.sh            # about 5 hours on the 2-core CPU
set -euo pipefail
OUT=${OUT:-results}
S=$OUT/paper_table3/sweep
clear_once() {  # $1 folder, $2 experiment-id prefix
  if [ ! -f "$1/.cleared-$2" ]; then rm -rf "$1"/"$2"-*; touch "$1/.cleared-$2"; fi
}
run_preset() {
  clear_once "$S" "$1"
  jaxswarm-sweep sweeps/paper_table2.toml --seeds 32 --only "$1-*" --out "$S"
}
run_preset original-code
clear_once "$OUT/defect_ablation" paper
jaxswarm-sweep sweeps/defect_ablation.toml --seeds 32 --out "$OUT/defect_ablation"
run_preset paper
run_preset improved
jaxswarm-sweep --table "$S" --table-out "$OUT/paper_table3"
python results/defect_ablation/make_table.py
python results/paper_table3/compare_issue14.py
