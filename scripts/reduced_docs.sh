#!/usr/bin/env bash
# docs/results/reduced: the reduced reproduction (sweeps/reduced.yaml). Run the sweep first (it
# resumes where it stopped); this builds its report (evaluation returns, each MADPO arm's probability of
# improvement over HAPPO) and copies the figures and tables (PNG, MD, numeric CSV) into docs/results/reduced/.
#
#   madpo sweep sweeps/reduced.yaml && scripts/reduced_docs.sh [--reps N]
set -euo pipefail
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$REPO"
MADPO=${MADPO:-.venv/bin/madpo}
OUT=docs/results/reduced
mkdir -p "$OUT"
"$MADPO" report reduced --name reduced --iqm --main madpo --main madpo_released --baselines happo "$@"
for f in fig2_task_curves.png fig4_iqm.png fig_aggregates.png fig_profiles.png \
         table_aggregates.md table_aggregates.csv table_final_returns.md table_final_returns.csv \
         table_improvement.md table_improvement.csv table_runs.md table_runs.csv \
         table5_throughput.md table5_throughput.csv fig_improvement.png \
         incentive_strength.md incentive_strength.csv incentive_strength.png; do
  [[ -f reports/reduced/$f ]] && cp "reports/reduced/$f" "$OUT/$f"
done
echo "reduced_docs: copied the report's figures and tables into $OUT/"
