"""Read-only results and reports: reading commands work and create nothing; writing commands
fail with one line naming the place.

A directory is made read-only the way a shared cluster makes it: a read-only bind mount (in a user and
mount namespace, so no privileges are needed), or, where namespaces are not allowed and the tests do not
run as root, by taking away the write bits.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
from pathlib import Path

import pytest
from madpo_process import run_madpo
from typer.testing import CliRunner

from harness.cli import app

SWEEP = (
    "name: ro\nbudget: smoke\nalgorithms: [happo]\nscenarios: [HalfCheetah-6x1]\nseeds: 1\n"
    "overrides: {train.n_envs: 2, train.rollout_steps: 50, budget.total_steps: 200, train.hidden: [16, 16],"
    " env.max_episode_steps: 50}\n"
    "executor: {workers: 1}\n"
)


def madpo(*args: str, read_only: Path | None = None) -> subprocess.CompletedProcess[str]:
    done = run_madpo(args, prefix=_read_only_wrapper(read_only) if read_only is not None else ())
    if (
        read_only is not None
        and done.returncode != 0
        and "mount" in done.stderr
        and "madpo" not in done.stderr
    ):
        pytest.skip(f"cannot make a read-only mount here: {done.stderr.strip()}")
    return done


def _namespaces_work() -> bool:
    probe = (
        subprocess.run(["unshare", "-rm", "true"], capture_output=True) if shutil.which("unshare") else None
    )
    return probe is not None and probe.returncode == 0


def _read_only_wrapper(directory: Path) -> list[str]:
    if _namespaces_work():
        script = 'mount --bind "$0" "$0" && mount -o remount,ro,bind "$0" "$0" && exec "$@"'
        return ["unshare", "-rm", "sh", "-c", script, str(directory)]
    if os.geteuid() == 0:
        pytest.skip("no user namespaces and running as root: nothing can make a directory read-only")
    for path in [directory, *directory.rglob("*")]:
        path.chmod(path.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    return []


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")}


@pytest.fixture(scope="module")
def finished_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A directory with a sweep file and its results: one done cell."""
    base = tmp_path_factory.mktemp("ro")
    (base / "ro.yaml").write_text(SWEEP)
    done = madpo("sweep", str(base / "ro.yaml"), "--results-dir", str(base / "results"))
    assert done.returncode == 0, done.stderr
    assert list((base / "results" / "ro").glob("*/lock")), (
        "the cell keeps its lock file: status must probe it"
    )
    return base


@pytest.mark.parametrize(
    "args",
    [
        ("status", "ro"),
        ("ls",),
        ("sweep", "{base}/ro.yaml", "--dry-run"),
    ],
    ids=["status", "ls", "sweep --dry-run"],
)
def test_reading_commands_work_on_read_only_results_and_create_nothing(
    finished_sweep: Path, args: tuple[str, ...]
) -> None:
    results = finished_sweep / "results"
    before = snapshot(results)
    argv = [a.format(base=finished_sweep) for a in args] + ["--results-dir", str(results)]
    done = madpo(*argv, read_only=results)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    assert snapshot(results) == before


def test_report_reads_read_only_results(finished_sweep: Path, tmp_path: Path) -> None:
    results = finished_sweep / "results"
    before = snapshot(results)
    done = madpo(
        "report", "ro", "--results-dir", str(results), "--reports-dir", str(tmp_path), read_only=results
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "ro" / "index.md").exists()
    assert snapshot(results) == before


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (
            ("sweep", "{base}/ro.yaml", "--results-dir", "{ro}/results"),
            "cannot write (Read-only file system)",
        ),
        (("train", "budget=smoke", "--run-dir", "{ro}/run"), "--run-dir must be a writable directory"),
        (
            ("report", "ro", "--results-dir", "{base}/results", "--reports-dir", "{ro}/reports"),
            "cannot write the report (Read-only file system); choose a writable --reports-dir",
        ),
    ],
    ids=["sweep", "train", "report"],
)
def test_writing_commands_on_a_read_only_place_fail_with_one_line(
    finished_sweep: Path, tmp_path: Path, args: tuple[str, ...], expected: str
) -> None:
    read_only = tmp_path / "ro"
    shutil.copytree(finished_sweep / "results", read_only / "results")
    (read_only / "results" / "ro" / "sweep.yaml").unlink()  # so the sweep must write before it runs
    before = snapshot(read_only)
    argv = [a.format(base=finished_sweep, ro=read_only) for a in args]
    done = madpo(*argv, read_only=read_only)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("madpo: error: "), done.stderr
    if not _namespaces_work():
        expected = expected.replace("Read-only file system", "Permission denied")
    assert expected in lines[0]
    assert snapshot(read_only) == before


@pytest.mark.parametrize("sweep", ["../victim", "/etc", "a/../../victim"])
def test_report_arguments_stay_inside_the_results_root(
    finished_sweep: Path, tmp_path: Path, sweep: str
) -> None:
    victim = finished_sweep / "victim"
    shutil.copytree(finished_sweep / "results" / "ro", victim, dirs_exist_ok=True)
    done = CliRunner().invoke(
        app,
        ["report", sweep, "--results-dir", str(finished_sweep / "results"), "--reports-dir", str(tmp_path)],
    )
    assert done.exit_code == 2
    assert done.stderr.strip() == (
        f"madpo: error: sweep {sweep!r}: not a sweep name; give the name of a directory directly under "
        f"--results-dir ({finished_sweep / 'results'})"
    )
    assert list(tmp_path.iterdir()) == []


def test_a_report_directory_is_readable_by_the_group(finished_sweep: Path, tmp_path: Path) -> None:
    """mkdtemp makes 0700 directories; colleagues on a shared cluster must be able to read a report."""
    done = CliRunner().invoke(
        app,
        ["report", "ro", "--results-dir", str(finished_sweep / "results"), "--reports-dir", str(tmp_path)],
    )
    assert done.exit_code == 0, done.output
    umask = os.umask(0)
    os.umask(umask)
    mode = stat.S_IMODE((tmp_path / "ro").stat().st_mode)
    assert mode == 0o777 & ~umask  # 0755 under the usual umask 022, as mkdir makes it
