#!/usr/bin/env bash
# Issue 14's re-runs, resumable: run from the repository root (or from a worktree of the same
# commit, with OUT pointing at the checkout's results). Before each sweep, the experiment
# folders made with the presets from before issue 14 are removed: exactly those the sweep would
# refuse as "a different config" (runtime.sweep.experiment_status). Finished re-run experiments
# are kept and skipped, so a killed run is simply started again.
#   bash results/paper_table3/rerun_issue14.sh            # hours on the 2-core CPU
set -euo pipefail
OUT=${OUT:-results}
S=$OUT/paper_table3/sweep
clear_stale() {  # $1 sweep file, $2 output folder: remove the folders of another config
  python - "$1" "$2" <<'PY'
import shutil, sys
from pathlib import Path
from jaxswarm.runtime import sweep as sw
plan, out = sw.load_sweep(sys.argv[1], seeds=32), Path(sys.argv[2])
for experiment in plan.experiments:
    try:
        sw.experiment_status(out, experiment)
    except sw.SweepError:
        shutil.rmtree(out / experiment.id)
        print(f"removed {experiment.id} (made with the presets before issue 14)")
PY
}
clear_stale sweeps/defect_ablation.toml "$OUT/defect_ablation"
jaxswarm-sweep sweeps/defect_ablation.toml --seeds 32 --out "$OUT/defect_ablation"
clear_stale sweeps/paper_table2.toml "$S"
for preset in paper-6x6-2uav original-code paper improved; do  # the ablation's references first
  jaxswarm-sweep sweeps/paper_table2.toml --seeds 32 --only "$preset-*" --out "$S"
done
jaxswarm-sweep --table "$S" --table-out "$OUT/paper_table3"
python results/defect_ablation/make_table.py
python results/paper_table3/compare_issue14.py > "$OUT/paper_table3/compare_issue14.md"
