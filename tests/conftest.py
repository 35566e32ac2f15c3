"""At the end of the session, every run log the test suite wrote is read with Foxglove's TypeScript MCAP
readers (tests/mcap_ts/read_logs.js: @mcap/core's indexed reader through the message indexes, and its stream
reader with CRCs validated), so the log format stays one that viewers open.

Logs the Python reader finds complete must read in full both ways, with the message count it reads; logs
the tests damage or cut on purpose are left out. The check needs Node and `npm ci` in tests/mcap_ts
(.ci/run does both); without them it is skipped with a note, unless MADPO_REQUIRE_MCAP_TS=1 (set by
.ci/run), when it fails the session.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

MCAP_TS = Path(__file__).resolve().parent / "mcap_ts"
BATCH = 200  # files per node process


def _ts_reader_missing() -> str | None:
    if shutil.which("node") is None:
        return "node is not installed"
    if not (MCAP_TS / "node_modules" / "@mcap" / "core").is_dir():
        return f"the npm packages are not installed (cd {MCAP_TS} && npm install)"
    return None


def _read_with_typescript(files: list[Path]) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for start in range(0, len(files), BATCH):
        batch = [str(f) for f in files[start : start + BATCH]]
        proc = subprocess.run(
            ["node", str(MCAP_TS / "read_logs.js"), *batch], capture_output=True, text=True, timeout=600
        )
        if proc.returncode != 0:
            raise RuntimeError(f"read_logs.js exited {proc.returncode}: {proc.stderr.strip()[-500:]}")
        for line in proc.stdout.splitlines():
            row = json.loads(line)
            out[row["file"]] = row
    return out


def check_logs_with_typescript(root: Path) -> tuple[int, list[str]]:
    """(logs checked, one line per failure) for every complete run log under `root`."""
    from harness.runlog import RunLogError, read_run

    complete: dict[Path, int] = {}
    for path in sorted(root.rglob("*.mcap")):
        try:
            log = read_run(path)
        except RunLogError:
            continue
        if log.complete and log.problem is None:
            complete[path] = sum(len(records) for records in log.records.values())
    if not complete:
        return 0, []
    results = _read_with_typescript(list(complete))
    failures = []
    for path, expected in complete.items():
        row = results.get(str(path))
        if row is None:
            failures.append(f"{path}: no answer from read_logs.js")
        elif row["error"]:
            failures.append(f"{path}: {row['error']}")
        elif row["indexed"] != expected or row["streamed"] != expected:
            failures.append(
                f"{path}: indexed {row['indexed']}, streamed {row['streamed']} messages; "
                f"Python read {expected}"
            )
    return len(complete), failures


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if hasattr(session.config, "workerinput"):
        return  # a pytest-xdist worker: the controller checks every worker's logs, under its own basetemp
    factory = getattr(session.config, "_tmp_path_factory", None)
    if factory is None or exitstatus not in (0, 1):
        return
    root = factory.getbasetemp()
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line("")
    say = reporter.write_line if reporter is not None else print
    missing = _ts_reader_missing()
    if missing:
        if os.environ.get("MADPO_REQUIRE_MCAP_TS") == "1":
            say(f"MCAP TypeScript check: cannot run ({missing}) but MADPO_REQUIRE_MCAP_TS=1")
            session.exitstatus = 1
        else:
            say(f"MCAP TypeScript check skipped: {missing}")
        return
    checked, failures = check_logs_with_typescript(root)
    say(
        f"MCAP TypeScript check: {checked} complete run logs under {root} read by @mcap/core, "
        f"{len(failures)} failed"
    )
    for line in failures[:20]:
        say(f"  {line}")
    if failures:
        session.exitstatus = 1
