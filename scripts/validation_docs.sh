#!/usr/bin/env bash
# docs/validation: madpo's HAPPO (sweeps/validation.yaml) beside HARL's own HAPPO (scripts/harl_reference.sh)
# on the same machine. Run both first; this rebuilds the report with HARL's curves drawn in and copies its
# figure and tables (PNG, MD, numeric CSV) into docs/validation/.
#
#   madpo sweep sweeps/validation.yaml && scripts/harl_reference.sh && scripts/validation_docs.sh
set -euo pipefail
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$REPO"
MADPO=${MADPO:-.venv/bin/madpo}
OUT=docs/validation
REFERENCE=$OUT/harl_reference.csv
[[ -f $REFERENCE ]] || { echo "validation_docs: $REFERENCE is missing; run scripts/harl_reference.sh" >&2; exit 1; }
"$MADPO" report validation --name validation --reference "HARL HAPPO=$REFERENCE" "$@"
for f in fig2_task_curves.png table_final_returns.md table_final_returns.csv table_aggregates.md \
         table_aggregates.csv table5_throughput.md table5_throughput.csv table_run_scores.md table_run_scores.csv; do
  [[ -f reports/validation/$f ]] && cp "reports/validation/$f" "$OUT/$f"
done
# the same comparison on training returns (a run's final score: its mean training return over the last 10 % of
# its steps, less noisy than one evaluation of 20 episodes), copied under names of their own
"$MADPO" report validation --name validation_train --metric train --reference "HARL HAPPO=$REFERENCE" "$@"
for f in fig2_task_curves table_final_returns; do
  for ext in png md csv; do
    [[ -f reports/validation_train/$f.$ext ]] && cp "reports/validation_train/$f.$ext" "$OUT/${f}_train.$ext"
  done
done
# madpo's and HARL's sides on the seeds all of them have (per robot and the IQM over both)
reps=2000
args=("$@")
for i in "${!args[@]}"; do
  case ${args[$i]} in
    --reps) reps=${args[$((i + 1))]:-2000} ;;
    --reps=*) reps=${args[$i]#--reps=} ;;
  esac
done
"$(dirname "$MADPO")/python" scripts/validation_equal_seeds.py --reps "$reps" --csv "$OUT/equal_seeds.csv"
echo "validation_docs: copied the report's figure and tables into $OUT/"
