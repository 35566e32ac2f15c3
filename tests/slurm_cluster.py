"""A real single-node Slurm cluster on localhost, for the test suite and for trying the slurm executor.

Debian's slurm-wlm, munge, slurmdbd and mariadb (installed by scripts/slurm_install.sh), every daemon on files
of its own under one directory, listening on 127.0.0.1 only, on ports picked free at start. Accounting
(slurmdbd over mariadb) is part of it because without it submitit never sees a job cancelled with scancel.
Every daemon runs in the foreground as a child we started; its process id and start time are recorded in
<root>/daemons.json, and `stop` signals exactly those processes (never by name), so a cluster started by hand
can be stopped from another shell:

    python tests/slurm_cluster.py up /tmp/madpo-slurm     # prints `export SLURM_CONF=...`
    python tests/slurm_cluster.py down /tmp/madpo-slurm   # and removes the directory
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

# Every binary the cluster runs; scripts/slurm_install.sh installs the packages that provide them.
REQUIRED_BINARIES = (
    "munged",
    "mariadbd",
    "mariadb-install-db",
    "mariadb",
    "slurmdbd",
    "slurmctld",
    "slurmd",
    "sinfo",
    "squeue",
    "sbatch",
    "scancel",
    "sacct",
    "scontrol",
)
INSTALL_SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "slurm_install.sh"
DAEMONS_FILE = "daemons.json"
CLUSTER_NAME = "madpo"
PARTITION = "debug"
# Seconds a requeued job waits before it starts again (Slurm's cred_expire; it refuses much less).
REQUEUE_DELAY_S = 5
TEMP_PREFIX = "madpo-slurm-"
# Small and lazy: a test database, not a durable one. Given to mariadb-install-db too, so the server
# does not resize the redo log it created at every start.
MARIADB_OPTIONS = (
    "--innodb-buffer-pool-size=32M",
    "--innodb-log-file-size=16M",
    "--innodb-flush-log-at-trx-commit=0",
    "--innodb-doublewrite=0",
    "--skip-log-bin",
)


class SlurmClusterError(RuntimeError):
    """The local cluster could not be brought up or stopped; the message says which daemon and why."""


def missing_binaries() -> list[str]:
    """The cluster's binaries that are not on PATH (root's sbin directories included)."""
    search_path = os.pathsep.join([os.environ.get("PATH", ""), "/usr/sbin", "/sbin"])
    return [name for name in REQUIRED_BINARIES if shutil.which(name, path=search_path) is None]


def ensure_installed() -> str | None:
    """Install the packages when they are missing and that is possible; return None, or why not (one line)."""
    if not missing_binaries():
        return None
    if os.geteuid() != 0:
        return f"Slurm is not installed ({', '.join(missing_binaries())} missing) and we are not root"
    if not INSTALL_SCRIPT.exists():
        return f"Slurm is not installed and {INSTALL_SCRIPT} is missing"
    result = subprocess.run(["bash", str(INSTALL_SCRIPT)], capture_output=True, text=True)
    still_missing = missing_binaries()
    if result.returncode != 0 or still_missing:
        tail = " ".join((result.stderr or result.stdout).strip().splitlines()[-1:])
        return f"{INSTALL_SCRIPT.name} failed (exit {result.returncode}): {tail or 'no output'}"
    return None


def _free_ports(count: int) -> list[int]:
    """Distinct ports free on 127.0.0.1 right now (held open together so they differ)."""
    sockets = []
    try:
        for _ in range(count):
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.bind(("127.0.0.1", 0))
            sockets.append(sock)
        return [sock.getsockname()[1] for sock in sockets]
    finally:
        for sock in sockets:
            sock.close()


def _process_start_ticks(pid: int) -> int | None:
    """The process's start time in clock ticks since boot (field 22 of /proc/<pid>/stat), None if gone.

    Recorded with the pid so that `stop` never signals an unrelated process that reused the id.
    """
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2 :].split()
    if fields[0] == "Z":  # a zombie has exited already
        return None
    return int(fields[19])


@dataclass
class Daemon:
    """One daemon we started: what it is, its process id and start time, its log file."""

    name: str
    pid: int
    start_ticks: int
    log: Path

    def alive(self) -> bool:
        with contextlib.suppress(ChildProcessError):
            os.waitpid(self.pid, os.WNOHANG)  # reap it if it is our child and has exited
        return _process_start_ticks(self.pid) == self.start_ticks

    def stop(self, grace_s: float = 10.0) -> None:
        """SIGTERM, then SIGKILL after `grace_s`; waits until the process is gone."""
        for sig, wait_s in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 5.0)):
            if not self.alive():
                return
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and self.alive():
                time.sleep(0.05)
        if self.alive():
            raise SlurmClusterError(f"{self.name} (pid {self.pid}) survived SIGKILL")


@dataclass
class LocalSlurmCluster:
    """A running local cluster: its directory, slurm.conf, and the daemons to stop (in start order)."""

    root: Path
    daemons: list[Daemon] = field(default_factory=list)
    owns_root: bool = False  # remove the directory on stop (it was a fresh temporary one)
    # The process whose lifetime the cluster shares (a test session); None for one started by hand.
    owner: tuple[int, int] | None = None  # (pid, start ticks)

    @property
    def slurm_conf(self) -> Path:
        return self.root / "etc" / "slurm.conf"

    @property
    def env(self) -> dict[str, str]:
        """Environment variables that point Slurm's client commands (and submitit) at this cluster."""
        return {"SLURM_CONF": str(self.slurm_conf)}

    def run(self, *command: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
        """Run a Slurm client command against this cluster; raises SlurmClusterError when it fails."""
        try:
            result = subprocess.run(
                list(command),
                capture_output=True,
                text=True,
                timeout=timeout_s,
                env={**os.environ, **self.env},
            )
        except subprocess.TimeoutExpired as error:
            raise SlurmClusterError(f"`{' '.join(command)}` took more than {timeout_s:.0f} s") from error
        if result.returncode != 0:
            message = " ".join(result.stderr.split()) or "no output"
            raise SlurmClusterError(f"`{' '.join(command)}` failed (exit {result.returncode}): {message}")
        return result

    def node_state(self) -> str:
        return self.run("sinfo", "--noheader", "--nodes=localhost", "--format=%T").stdout.strip()

    def save(self) -> None:
        record = {
            "owns_root": self.owns_root,
            "owner": list(self.owner) if self.owner else None,
            "daemons": [
                {"name": d.name, "pid": d.pid, "start_ticks": d.start_ticks, "log": str(d.log)}
                for d in self.daemons
            ],
        }
        path = self.root / DAEMONS_FILE
        path.with_suffix(".tmp").write_text(json.dumps(record, indent=1))
        path.with_suffix(".tmp").replace(path)

    @classmethod
    def load(cls, root: Path) -> LocalSlurmCluster:
        """The cluster recorded under `root` by `start_local_cluster` (from its daemons.json)."""
        path = Path(root) / DAEMONS_FILE
        try:
            record = json.loads(path.read_text())
            daemons = [
                Daemon(d["name"], int(d["pid"]), int(d["start_ticks"]), Path(d["log"]))
                for d in record["daemons"]
            ]
        except FileNotFoundError as error:
            raise SlurmClusterError(f"{path}: no cluster recorded there") from error
        except (ValueError, KeyError, TypeError) as error:
            raise SlurmClusterError(f"{path}: damaged record ({error})") from error
        owner = record.get("owner")
        return cls(
            root=Path(root),
            daemons=daemons,
            owns_root=bool(record.get("owns_root", False)),
            owner=(int(owner[0]), int(owner[1])) if owner else None,
        )

    def abandoned(self) -> bool:
        """Whether the process this cluster belonged to is gone (e.g. a test session killed with SIGKILL)."""
        return self.owner is not None and _process_start_ticks(self.owner[0]) != self.owner[1]

    def stop(self, remove_root: bool | None = None) -> None:
        """Cancel every job, stop the daemons (last started first) by their recorded ids, remove the files."""
        if any(d.name == "slurmctld" and d.alive() for d in self.daemons):
            with contextlib.suppress(SlurmClusterError):
                self.run("scancel", "--full", "--quiet", f"--partition={PARTITION}", timeout_s=10)
                # Give slurmd a moment to end the job steps it runs before it stops itself.
                deadline = time.monotonic() + 10
                while time.monotonic() < deadline and self.run("squeue", "--noheader").stdout.strip():
                    time.sleep(0.2)
        errors = []
        for daemon in reversed(self.daemons):
            try:
                daemon.stop()
            except SlurmClusterError as error:
                errors.append(str(error))
        if errors:
            raise SlurmClusterError("; ".join(errors))
        if remove_root if remove_root is not None else self.owns_root:
            shutil.rmtree(self.root, ignore_errors=True)
        else:
            (self.root / DAEMONS_FILE).unlink(missing_ok=True)


def _write_private(path: Path, text: str) -> None:
    """Write a file only its owner can read (slurmdbd refuses a password file that others can read)."""
    path.write_text(text)
    path.chmod(0o600)


def _log_tail(path: Path, lines: int = 3) -> str:
    """The last lines of a daemon's log, or of what it printed when it died before opening its log."""
    for candidate in (path, path.parent / f"{path.stem}.console"):
        with contextlib.suppress(OSError):
            tail = candidate.read_text(errors="replace").strip().splitlines()[-lines:]
            if tail:
                return " | ".join(line.strip() for line in tail)
    return f"nothing in {path}"


def _wait_until(
    ready: Callable[[], bool], what: str, daemon: Daemon | None, timeout_s: float, poll_s: float = 0.05
) -> None:
    """Poll `ready()` until true; fail early, with the daemon's log tail, when the daemon dies."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if ready():
            return
        if daemon is not None and not daemon.alive():
            raise SlurmClusterError(f"{daemon.name} exited while waiting for {what}: {_log_tail(daemon.log)}")
        time.sleep(poll_s)
    log = f": {_log_tail(daemon.log)}" if daemon is not None else ""
    raise SlurmClusterError(f"timed out after {timeout_s:.0f} s waiting for {what}{log}")


def _port_open(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.settimeout(0.2)
        return sock.connect_ex(("127.0.0.1", port)) == 0


def _spawn(
    cluster: LocalSlurmCluster, name: str, command: list[str], log: Path, env: dict[str, str]
) -> Daemon:
    """Start a daemon in the foreground, in a session of its own (a Ctrl-C in our terminal misses it)."""
    console_log = cluster.root / "log" / f"{name}.console"
    with console_log.open("ab") as out:
        process = subprocess.Popen(
            command,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            env={**os.environ, **env},
            start_new_session=True,
            cwd=cluster.root,
        )
    ticks = _process_start_ticks(process.pid)
    daemon = Daemon(name=name, pid=process.pid, start_ticks=ticks if ticks is not None else -1, log=log)
    cluster.daemons.append(daemon)
    cluster.save()
    if ticks is None:
        raise SlurmClusterError(f"{name} exited at once: {_log_tail(console_log)}")
    return daemon


def _slurm_conf(root: Path, ports: dict[str, int], munge_socket: Path, cpus: int) -> str:
    host = socket.gethostname().split(".")[0]
    return f"""# Written by tests/slurm_cluster.py: a one-node cluster on 127.0.0.1 for madpo's tests.
ClusterName={CLUSTER_NAME}
SlurmctldHost={host}(127.0.0.1)
SlurmctldPort={ports["slurmctld"]}
SlurmdPort={ports["slurmd"]}
# Bind to the configured (loopback) addresses, not to every interface.
CommunicationParameters=NoInAddrAny,NoCtldInAddrAny
AuthType=auth/munge
CredType=cred/munge
# cred_expire is also how long a requeued job waits before it may start again (default 120 s).
AuthInfo=socket={munge_socket},cred_expire={REQUEUE_DELAY_S}
SlurmUser=root
SlurmdUser=root
StateSaveLocation={root}/state
SlurmdSpoolDir={root}/spool
SlurmctldPidFile={root}/run/slurmctld.pid
SlurmdPidFile={root}/run/slurmd.pid
SlurmctldLogFile={root}/log/slurmctld.log
SlurmdLogFile={root}/log/slurmd.log
PlugStackConfig={root}/etc/plugstack.conf
# No cgroups in a container: track processes through /proc and bind nothing.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MailProg=/bin/true
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=127.0.0.1
AccountingStoragePort={ports["slurmdbd"]}
# Without this slurmctld dies at start with "we have no TRES".
AccountingStoragePass={munge_socket}
ReturnToService=2
# A cancelled job's processes get SIGKILL 2 s after SIGTERM (submitit ignores SIGTERM).
KillWait=2
MessageTimeout=10
InactiveLimit=0
MinJobAge=600
SchedulerType=sched/backfill
# Look at pending jobs every second (defaults 60 s and 30 s): a requeued job otherwise idles long after
# its begin time, and a released array waits for the next pass.
SchedulerParameters=sched_interval=1,bf_interval=1
NodeName=localhost NodeAddr=127.0.0.1 NodeHostname=localhost CPUs={cpus} State=UNKNOWN
PartitionName={PARTITION} Nodes=localhost Default=YES MaxTime=INFINITE State=UP
"""


def _slurmdbd_conf(root: Path, ports: dict[str, int], munge_socket: Path, db_password: str) -> str:
    return f"""# Written by tests/slurm_cluster.py.
AuthType=auth/munge
AuthInfo=socket={munge_socket}
DbdHost=localhost
DbdAddr=127.0.0.1
DbdPort={ports["slurmdbd"]}
CommunicationParameters=NoInAddrAny
SlurmUser=root
LogFile={root}/log/slurmdbd.log
PidFile={root}/run/slurmdbd.pid
StorageType=accounting_storage/mysql
StorageHost=127.0.0.1
StoragePort={ports["mariadb"]}
StorageUser=slurm
StoragePass={db_password}
StorageLoc=slurm_acct_db
"""


def stop_abandoned_clusters() -> list[Path]:
    """Stop the temporary clusters whose owning process died without stopping them; return their dirs.

    Only clusters recorded with an owner (those of `local_cluster`) are considered, by their recorded ids.
    """
    stopped = []
    for record in sorted(Path(tempfile.gettempdir()).glob(f"{TEMP_PREFIX}*/{DAEMONS_FILE}")):
        try:
            cluster = LocalSlurmCluster.load(record.parent)
            if cluster.abandoned():
                cluster.stop()
                stopped.append(cluster.root)
        except SlurmClusterError:
            continue  # damaged or half-removed: not ours to guess about
    return stopped


def start_local_cluster(
    root: Path | None = None, cpus: int = 2, timeout_s: float = 60.0, owned: bool = False
) -> LocalSlurmCluster:
    """Bring up munged, mariadb, slurmdbd, slurmctld and slurmd under `root`; return once the node is idle.

    `root` (default: a fresh temporary directory, removed on stop) must be empty or absent. `owned`
    records this process as the owner, so `stop_abandoned_clusters` stops the cluster if this process dies
    first. On any failure the daemons started so far are stopped before the error is raised.
    """
    missing = missing_binaries()
    if missing:
        raise SlurmClusterError(f"not installed: {', '.join(missing)} (run scripts/slurm_install.sh)")
    if os.geteuid() != 0:
        raise SlurmClusterError("the local cluster runs as root (slurmd starts each job as its user)")
    if root is None:
        cluster = LocalSlurmCluster(root=Path(tempfile.mkdtemp(prefix=TEMP_PREFIX)), owns_root=True)
    else:
        root = Path(root).resolve()
        if (root / DAEMONS_FILE).exists():
            raise SlurmClusterError(f"{root}: a cluster is already recorded there (stop it first)")
        if root.exists() and any(root.iterdir()):
            raise SlurmClusterError(f"{root}: not empty; give an empty or new directory")
        root.mkdir(parents=True, exist_ok=True)
        cluster = LocalSlurmCluster(root=root)
    if owned:
        cluster.owner = (os.getpid(), _process_start_ticks(os.getpid()) or -1)
    try:
        _bring_up(cluster, cpus, timeout_s)
    except BaseException:
        with contextlib.suppress(SlurmClusterError):
            cluster.stop()
        raise
    return cluster


def _bring_up(cluster: LocalSlurmCluster, cpus: int, timeout_s: float) -> None:
    root = cluster.root
    # munged wants its socket's directories searchable by all and writable by no one else.
    root.chmod(0o755)
    for sub in ("etc", "run", "log", "state", "spool", "munge", "mysql"):
        (root / sub).mkdir(exist_ok=True)
        (root / sub).chmod(0o755)
    ports = dict(zip(("slurmctld", "slurmd", "slurmdbd", "mariadb"), _free_ports(4), strict=True))
    munge_socket = root / "munge" / "munge.socket"
    slurm_env = {"SLURM_CONF": str(cluster.slurm_conf)}

    # munge: its own key, socket, pid, seed and log files.
    munge_key = root / "munge" / "munge.key"
    munge_key.write_bytes(secrets.token_bytes(1024))
    munge_key.chmod(0o600)
    munged = _spawn(
        cluster,
        "munged",
        [
            "munged",
            "--foreground",
            f"--key-file={munge_key}",
            f"--socket={munge_socket}",
            f"--pid-file={root / 'run' / 'munged.pid'}",
            f"--seed-file={root / 'munge' / 'munged.seed'}",
            f"--log-file={root / 'log' / 'munged.log'}",
        ],
        root / "log" / "munged.log",
        {},
    )

    # mariadb for slurmdbd: a fresh data directory, TCP on 127.0.0.1 only, one user for Slurm.
    datadir = root / "mysql" / "data"
    mysql_socket = root / "mysql" / "mysqld.sock"
    install = subprocess.run(
        [
            "mariadb-install-db",
            "--no-defaults",
            f"--datadir={datadir}",
            "--user=root",
            "--auth-root-authentication-method=normal",
            "--skip-test-db",
            "--skip-name-resolve",
            *MARIADB_OPTIONS,
        ],
        capture_output=True,
        text=True,
    )
    if install.returncode != 0:
        raise SlurmClusterError(f"mariadb-install-db failed: {' '.join(install.stderr.split()[-30:])}")
    mariadb_log = root / "log" / "mariadbd.log"
    mariadb = _spawn(
        cluster,
        "mariadbd",
        [
            "mariadbd",
            "--no-defaults",
            f"--datadir={datadir}",
            f"--socket={mysql_socket}",
            f"--pid-file={root / 'run' / 'mariadbd.pid'}",
            f"--log-error={mariadb_log}",
            f"--port={ports['mariadb']}",
            "--bind-address=127.0.0.1",
            "--skip-name-resolve",
            "--user=root",
            *MARIADB_OPTIONS,
        ],
        mariadb_log,
        {},
    )
    _wait_until(munge_socket.exists, "munged's socket", munged, timeout_s)
    _wait_until(lambda: _port_open(ports["mariadb"]), "mariadb to listen", mariadb, timeout_s)
    db_password = secrets.token_hex(16)
    grant = subprocess.run(
        ["mariadb", "--no-defaults", f"--socket={mysql_socket}", "--user=root"],
        input=(
            f"CREATE USER 'slurm'@'127.0.0.1' IDENTIFIED BY '{db_password}';\n"
            "GRANT ALL ON slurm_acct_db.* TO 'slurm'@'127.0.0.1';\n"
        ),
        capture_output=True,
        text=True,
    )
    if grant.returncode != 0:
        raise SlurmClusterError(f"creating the mariadb user failed: {' '.join(grant.stderr.split())}")

    # Slurm: slurmdbd reads slurmdbd.conf from the directory of $SLURM_CONF.
    (root / "etc" / "plugstack.conf").write_text("")
    cluster.slurm_conf.write_text(_slurm_conf(root, ports, munge_socket, cpus))
    _write_private(root / "etc" / "slurmdbd.conf", _slurmdbd_conf(root, ports, munge_socket, db_password))
    slurmdbd = _spawn(cluster, "slurmdbd", ["slurmdbd", "-D"], root / "log" / "slurmdbd.log", slurm_env)
    _wait_until(lambda: _port_open(ports["slurmdbd"]), "slurmdbd to listen", slurmdbd, timeout_s)
    slurmctld = _spawn(
        cluster, "slurmctld", ["slurmctld", "-D", "-i"], root / "log" / "slurmctld.log", slurm_env
    )
    _wait_until(lambda: _port_open(ports["slurmctld"]), "slurmctld to listen", slurmctld, timeout_s)
    slurmd = _spawn(
        cluster, "slurmd", ["slurmd", "-D", "-N", "localhost"], root / "log" / "slurmd.log", slurm_env
    )

    def node_idle() -> bool:
        try:
            return cluster.node_state() == "idle"
        except SlurmClusterError:
            return False

    _wait_until(node_idle, "the node to be idle in sinfo", slurmd, timeout_s, poll_s=0.1)


@contextlib.contextmanager
def local_cluster(root: Path | None = None, cpus: int = 2) -> Iterator[LocalSlurmCluster]:
    """A cluster for the duration of a `with` block, with $SLURM_CONF set in this process meanwhile.

    Clusters left running by an earlier owner that died (a killed test session) are stopped first.
    """
    stop_abandoned_clusters()
    cluster = start_local_cluster(root, cpus=cpus, owned=True)
    previous = os.environ.get("SLURM_CONF")
    os.environ.update(cluster.env)
    try:
        yield cluster
    finally:
        if previous is None:
            os.environ.pop("SLURM_CONF", None)
        else:
            os.environ["SLURM_CONF"] = previous
        cluster.stop()


def main(argv: list[str]) -> int:
    usage = "usage: python tests/slurm_cluster.py up|down DIR [--cpus N]"
    if len(argv) < 2 or argv[0] not in ("up", "down"):
        print(usage, file=sys.stderr)
        return 2
    action, root = argv[0], Path(argv[1])
    try:
        if action == "up":
            cpus = int(argv[argv.index("--cpus") + 1]) if "--cpus" in argv else 2
            started = time.monotonic()
            cluster = start_local_cluster(root, cpus=cpus)
            print(f"slurm cluster up in {time.monotonic() - started:.1f} s under {cluster.root}")
            print(f"logs in {cluster.root / 'log'}; stop with: python tests/slurm_cluster.py down {root}")
            print(f"export SLURM_CONF={cluster.slurm_conf}")
        else:
            LocalSlurmCluster.load(root).stop(remove_root=True)
            print(f"slurm cluster under {root} stopped and its directory removed")
    except (SlurmClusterError, ValueError, IndexError) as error:
        print(f"slurm_cluster: error: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
