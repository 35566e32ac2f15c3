#!/usr/bin/env bash
# The confirmatory study of issue 27 (sweeps/answer.yaml) run scenario by scenario, cheapest first, with
# a scenario of each robot family in the first four: a study cut short then has whole scenarios at all
# eight seeds of every arm (the plan cuts scenarios, never seeds). Resumable: run it again, and it skips
# what is done. Options after the script's name go to every `madpo sweep` call (e.g. --results-dir).
#
#   scripts/answer_by_scenario.sh --results-dir /work/studies/results
#
# Stop it by stopping the sweep (SIGTERM to the `madpo sweep` process): every unfinished cell stays
# resumable, and the script ends with the sweep's exit code 130 instead of starting the next scenario.
set -uo pipefail
MADPO=${MADPO:-madpo}
ORDER=(HalfCheetah-2x3,HalfCheetah-6x1 Walker2d-3x2 Ant-2x4 Walker2d-6x1 Ant-4x2)
status=0
for envs in "${ORDER[@]}"; do
  "$MADPO" sweep sweeps/answer.yaml --only "env=$envs" "$@"
  code=$?
  if [[ $code == 130 || $code == 2 ]]; then exit "$code"; fi  # stopped, or refused: go no further
  if [[ $code != 0 ]]; then status=$code; fi  # a failed cell: say so at the end, run the others
done
exit "$status"
