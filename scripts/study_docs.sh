#!/usr/bin/env bash
# docs/results/<sweep>: a study's report as the docs keep it. Builds `madpo report <sweep>` (evaluation
# returns, the IQM curves) with the options given after the sweep's name, then copies its figures and
# tables (PNG, Markdown, numeric CSV) into docs/results/<sweep>/, without the report's index (it links
# the PDF and LaTeX copies). The README beside them, with the command, commit, machine and date, is
# written by hand.
#
#   scripts/study_docs.sh select --results-dir /work/studies/results --main madpo --baselines happo
set -euo pipefail
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$REPO"
MADPO=${MADPO:-.venv/bin/madpo}
SWEEP=${1:?usage: scripts/study_docs.sh SWEEP [madpo report options]}
shift
OUT=docs/results/$SWEEP
REPORTS=$(mktemp -d)
trap 'rm -rf "$REPORTS"' EXIT
"$MADPO" report "$SWEEP" --name "$SWEEP" --iqm --metric eval --reports-dir "$REPORTS" "$@"
mkdir -p "$OUT"
shopt -s nullglob
for f in "$REPORTS/$SWEEP"/*.png "$REPORTS/$SWEEP"/*.md "$REPORTS/$SWEEP"/*.csv; do
  name=$(basename "$f")
  [[ $name == index.md ]] && continue  # it links the PDF and LaTeX copies, which the docs do not keep
  cp "$f" "$OUT/$name"
done
echo "study_docs: copied the report of $SWEEP into $OUT/"
