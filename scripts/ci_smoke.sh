#!/usr/bin/env bash
# The CI smoke sweep: run sweeps/smoke.yaml on 2 workers, SIGKILL the whole sweep (launcher and
# workers) part-way, run it again, and check that every cell is done exactly once: cells done before the
# kill were not run again, interrupted cells resumed from their checkpoint, every log is complete with
# each iteration exactly once. Then build the report when the report command exists.
#
# Results go to a fresh directory (SMOKE_RESULTS, default a new temp dir) so nothing of the user's is
# touched; the report is written under SMOKE_REPORTS (default reports/).
set -euo pipefail
cd "$(dirname "$0")/.."

MADPO=.venv/bin/madpo
PY=.venv/bin/python
RESULTS=${SMOKE_RESULTS:-$(mktemp -d -t madpo-smoke-XXXXXX)}
REPORTS=${SMOKE_REPORTS:-reports}
LOG=$RESULTS/first-run.log
TIMEOUT_S=${SMOKE_TIMEOUT_S:-900}
mkdir -p "$RESULTS"
echo "smoke: results in $RESULTS"
if [ -e "$RESULTS/smoke" ]; then
    echo "smoke: $RESULTS/smoke already exists; point SMOKE_RESULTS at an empty directory" >&2
    exit 1
fi

# 1. Start the sweep in its own process group, so one SIGKILL reaches the launcher and all its workers.
setsid "$MADPO" sweep sweeps/smoke.yaml --workers 2 --results-dir "$RESULTS" >"$LOG" 2>&1 &
sweep_pid=$!

# 2. Kill it part-way: once at least one cell is done and another has a checkpoint but is not done.
"$PY" - "$RESULTS/smoke" "$TIMEOUT_S" "$sweep_pid" <<'EOF'
import json, os, sys, time
from pathlib import Path

root, timeout, pid = Path(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
deadline = time.monotonic() + timeout
while time.monotonic() < deadline:
    done = mid_run = 0
    for state_path in root.glob("*/state.json"):
        try:
            status = json.loads(state_path.read_text())["status"]
        except (OSError, ValueError, KeyError):
            continue
        done += status == "done"
        mid_run += status == "running" and (state_path.parent / "checkpoint.pt").exists()
    if done >= 1 and mid_run >= 1:
        print(f"smoke: killing the sweep with {done} cells done and {mid_run} mid-run")
        sys.exit(0)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        sys.exit("smoke: the sweep ended before it could be killed part-way (see first-run.log)")
    time.sleep(0.2)
sys.exit(f"smoke: no cell reached a checkpoint within {timeout:.0f} s")
EOF
kill -KILL -- "-$sweep_pid"
wait "$sweep_pid" 2>/dev/null || true
echo "smoke: first run killed; its output:"
tail -n 5 "$LOG" || true

# Record what was done before the kill: those cells must not run again.
"$PY" - "$RESULTS/smoke" >"$RESULTS/before.json" <<'EOF'
import json, sys
from pathlib import Path

states = [json.loads(p.read_text()) for p in Path(sys.argv[1]).glob("*/state.json")]
print(json.dumps({s["cell_id"]: s for s in states}))
EOF

# 3. Run it again: done cells are skipped, interrupted ones resume.
"$MADPO" sweep sweeps/smoke.yaml --workers 2 --results-dir "$RESULTS"

# 4. Check every cell: done once, complete log, each iteration exactly once.
"$PY" - "$RESULTS/smoke" "$RESULTS/before.json" <<'EOF'
import json, math, sys
from pathlib import Path

from omegaconf import OmegaConf

from harness.runlog import read_run
from harness.sweep import expand, load_sweep

root, before = Path(sys.argv[1]), json.loads(Path(sys.argv[2]).read_text())
cells = expand(load_sweep("sweeps/smoke.yaml"))
problems, resumed = [], 0
for cell in cells:
    cell_dir = root / cell.cell_id
    state = json.loads((cell_dir / "state.json").read_text())
    if state["status"] != "done":
        problems.append(f"{cell.cell_id}: status {state['status']}")
        continue
    old = before.get(cell.cell_id)
    if old is not None and old["status"] == "done":
        if (state["attempts"], state["finished"]) != (old["attempts"], old["finished"]):
            problems.append(f"{cell.cell_id}: was done before the kill but ran again")
    elif old is not None and old["status"] == "running":
        resumed += 1
        if state["attempts"] != old["attempts"] + 1:
            problems.append(f"{cell.cell_id}: {state['attempts']} attempts after {old['attempts']}")
    cfg = OmegaConf.load(cell_dir / "config.yaml")
    expected = list(range(math.ceil(cfg.budget.total_steps / (cfg.train.n_envs * cfg.train.rollout_steps))))
    log = read_run(cell_dir / "run.mcap")
    iterations = [r["iteration"] for r in log.records.get("iteration", [])]
    if not log.complete or log.problem:
        problems.append(f"{cell.cell_id}: log incomplete ({log.problem})")
    if iterations != expected:
        problems.append(f"{cell.cell_id}: iterations {iterations}, expected {expected}")
    if log.metadata.get("cell", {}).get("cell_id") != cell.cell_id:
        problems.append(f"{cell.cell_id}: log lacks its cell metadata")
if resumed == 0:
    problems.append("no cell was interrupted mid-run, so resuming was not exercised")
for line in problems:
    print(f"smoke: FAIL {line}", file=sys.stderr)
if problems:
    sys.exit(1)
print(f"smoke: OK: {len(cells)} cells done exactly once ({resumed} resumed after SIGKILL), complete logs")
EOF

# 5. The report, when the report command exists.
if "$MADPO" report --help >/dev/null 2>&1; then
    "$MADPO" report smoke --iqm --results-dir "$RESULTS" --reports-dir "$REPORTS"
else
    echo "smoke: no 'madpo report' command yet; report step skipped"
fi
