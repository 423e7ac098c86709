"""The engines a user runs beyond one machine, started for real by the tests: a single-node
SLURM cluster with accounting (munged, MariaDB, slurmdbd, slurmctld, slurmd; Debian's
``slurm-wlm``, ``slurmdbd``, ``munge`` and ``mariadb-server``) and a shared tracking server
(PostgreSQL, Debian's ``postgresql``, behind ``mlflow server``), each on its own socket,
port and folder, so that nothing of the machine's own services is used or changed.

Missing packages skip the tests that need them, except under ``QRLAB_REQUIRE_SERVICES=1``
(set by ``.ci/run``, which installs them), where they fail.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

#: What the cluster needs on the PATH (Debian: slurm-wlm slurmdbd munge mariadb-server).
SLURM_PROGRAMS = ("munged", "mariadbd", "mariadb-install-db", "slurmdbd", "slurmctld", "slurmd")


def require(programs: tuple[str, ...], packages: str) -> None:
    """Skip the test where ``programs`` are missing (fail under ``QRLAB_REQUIRE_SERVICES``)."""
    missing = [p for p in programs if shutil.which(p) is None]
    if not missing:
        return
    message = f"{', '.join(missing)} not installed (apt-get install {packages})"
    if os.environ.get("QRLAB_REQUIRE_SERVICES") == "1":
        pytest.fail(message)
    pytest.skip(message)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(ready, what: str, timeout: float = 60.0, log: Path | None = None) -> None:
    """Poll ``ready()`` until it is true; fail with ``log``'s tail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not ready():
        if time.monotonic() > deadline:
            tail = log.read_text()[-3000:] if log is not None and log.exists() else ""
            raise RuntimeError(f"{what} did not start in {timeout:.0f} s\n{tail}")
        time.sleep(0.25)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, ended but not reaped, does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _succeeds(*command: str, env: dict[str, str] | None = None) -> bool:
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=30)
    return done.returncode == 0


class SlurmCluster:
    """A one-node SLURM cluster in ``root``: ``env`` is what a client (sbatch, squeue, sacct,
    the submitit launcher) needs to reach it; :attr:`partition` takes the jobs."""

    partition = "debug"
    cluster = "qrlab-test"

    def __init__(self, root: Path) -> None:
        self.root = root
        self.host = socket.gethostname().split(".")[0]
        self.ports = {name: free_port() for name in ("db", "dbd", "ctld", "d")}
        self.munge_socket = root / "munge" / "munge.sock"
        self.conf = root / "slurm.conf"
        self.env = {**os.environ, "SLURM_CONF": str(self.conf)}
        self._pids: list[Path] = []
        self._children: list[subprocess.Popen] = []

    def start(self) -> None:
        self._munge()
        self._database()
        self._write_conf()
        self._daemon(["slurmdbd"], "slurmdbd", "slurmdbd.pid")
        wait_for(
            lambda: _succeeds("sacctmgr", "-n", "list", "cluster", env=self.env),
            "slurmdbd",
            log=self.root / "slurmdbd.log",
        )
        subprocess.run(
            ["sacctmgr", "-i", "add", "cluster", self.cluster],
            env=self.env,
            check=True,
            capture_output=True,
        )
        self._daemon(["slurmctld", "-f", str(self.conf)], "slurmctld", "slurmctld.pid")
        self._daemon(["slurmd", "-f", str(self.conf)], "slurmd", "slurmd.pid")
        wait_for(self._node_idle, "slurmd", log=self.root / "slurmd.log")

    def stop(self) -> None:
        """Cancel every job, then stop the daemons in reverse order (their pid files)."""
        subprocess.run(["scancel", "--full", "-u", os.environ.get("USER", "root")], env=self.env)
        for pid_file in reversed(self._pids):
            try:
                pid = int(pid_file.read_text())
                os.kill(pid, 15)
            except (OSError, ValueError):
                continue
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and _alive(pid):
                time.sleep(0.1)
        for child in self._children:  # reaped, not left a zombie
            child.wait(timeout=20)

    def _munge(self) -> None:
        folder = self.munge_socket.parent
        folder.mkdir(mode=0o700)
        key = folder / "munge.key"
        key.write_bytes(os.urandom(1024))
        key.chmod(0o600)
        pid = folder / "munged.pid"
        subprocess.run(
            [
                "munged",
                "--force",
                f"--socket={self.munge_socket}",
                f"--key-file={key}",
                f"--pid-file={pid}",
                f"--seed-file={folder / 'seed'}",
                f"--log-file={folder / 'munged.log'}",
            ],
            check=True,
        )
        self._pids.append(pid)

    def _database(self) -> None:
        data = self.root / "db"
        subprocess.run(
            ["mariadb-install-db", f"--datadir={data}", "--user=root", "--skip-test-db"],
            check=True,
            capture_output=True,
        )
        sock, pid = self.root / "db.sock", self.root / "db.pid"
        log = self.root / "db.err"
        server = subprocess.Popen(
            [
                "mariadbd",
                f"--datadir={data}",
                f"--socket={sock}",
                f"--port={self.ports['db']}",
                "--bind-address=127.0.0.1",
                "--user=root",
                f"--pid-file={pid}",
                f"--log-error={log}",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        self._children.append(server)
        self._pids.append(pid)
        sql = ["mariadb", "-S", str(sock), "-u", "root"]
        wait_for(lambda: _succeeds(*sql, "-e", "SELECT 1"), "MariaDB", log=log)
        grant = (
            "CREATE USER 'slurm'@'127.0.0.1' IDENTIFIED BY 'slurm'; "
            "GRANT ALL ON slurm_acct_db.* TO 'slurm'@'127.0.0.1';"
        )
        subprocess.run([*sql, "-e", grant], check=True)

    def _write_conf(self) -> None:
        r, p = self.root, self.ports
        for folder in ("state", "spool"):
            (r / folder).mkdir()
        munge = f"AuthType=auth/munge\nAuthInfo=socket={self.munge_socket}\n"
        self.conf.write_text(
            f"ClusterName={self.cluster}\nSlurmctldHost={self.host}\n{munge}"
            "SlurmUser=root\nSlurmdUser=root\n"
            f"SlurmctldPort={p['ctld']}\nSlurmdPort={p['d']}\n"
            f"StateSaveLocation={r / 'state'}\nSlurmdSpoolDir={r / 'spool'}\n"
            f"SlurmctldPidFile={r / 'slurmctld.pid'}\nSlurmdPidFile={r / 'slurmd.pid'}\n"
            f"SlurmctldLogFile={r / 'slurmctld.log'}\nSlurmdLogFile={r / 'slurmd.log'}\n"
            "ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\nMpiDefault=none\n"
            "SelectType=select/cons_tres\nSelectTypeParameters=CR_CPU\nReturnToService=2\n"
            "JobAcctGatherType=jobacct_gather/linux\n"
            "AccountingStorageType=accounting_storage/slurmdbd\n"
            f"AccountingStorageHost=localhost\nAccountingStoragePort={p['dbd']}\n"
            # the munge socket of the accounting connection (clients' sacct included)
            f"AccountingStoragePass={self.munge_socket}\n"
            f"NodeName={self.host} CPUs={os.cpu_count()} State=UNKNOWN\n"
            f"PartitionName={self.partition} Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n"
        )
        dbd = r / "slurmdbd.conf"  # slurmdbd reads it beside SLURM_CONF
        dbd.write_text(
            f"{munge}DbdHost=localhost\nDbdPort={p['dbd']}\nSlurmUser=root\n"
            f"LogFile={r / 'slurmdbd.log'}\nPidFile={r / 'slurmdbd.pid'}\n"
            "StorageType=accounting_storage/mysql\n"
            f"StorageHost=127.0.0.1\nStoragePort={p['db']}\n"
            "StorageUser=slurm\nStoragePass=slurm\nStorageLoc=slurm_acct_db\n"
        )
        dbd.chmod(0o600)

    def _daemon(self, command: list[str], name: str, pid_file: str) -> None:
        subprocess.run(command, env=self.env, check=True)
        pid = self.root / pid_file
        wait_for(pid.exists, name, log=self.root / f"{name}.log")
        self._pids.append(pid)

    def _node_idle(self) -> bool:
        done = subprocess.run(
            ["sinfo", "-h", "-o", "%t"], env=self.env, capture_output=True, text=True
        )
        return done.stdout.strip() == "idle"

    def jobs(self, settled: bool = False) -> dict[str, str]:
        """Every job the cluster ran, by id: its state (sacct, allocations only); ``settled``:
        once none is running any more (a job's result is read before its end is
        accounted)."""
        if settled:
            busy = ("PENDING", "RUNNING", "COMPLETING")
            wait_for(lambda: not set(self.jobs().values()) & set(busy), "the jobs' end", 60)
        done = subprocess.run(
            ["sacct", "-X", "-n", "-P", "-o", "JobID,State"],
            env=self.env,
            capture_output=True,
            text=True,
            check=True,
        )
        rows = [line.split("|") for line in done.stdout.splitlines() if line]
        return {job: state.split()[0] for job, state in rows}


@contextmanager
def slurm_cluster(root: Path) -> Iterator[SlurmCluster]:
    """A running :class:`SlurmCluster` in ``root``, stopped afterwards."""
    require(SLURM_PROGRAMS, "slurm-wlm slurmdbd munge mariadb-server")
    cluster = SlurmCluster(root)
    try:
        cluster.start()
        yield cluster
    finally:
        cluster.stop()


#: PostgreSQL's server programs (Debian: postgresql), run as its system user.
POSTGRES_BIN = Path("/usr/lib/postgresql/15/bin")


class TrackingServer:
    """PostgreSQL in its own folder and port, and ``mlflow server`` over it: :attr:`uri` is
    what ``tracking.uri`` takes. PostgreSQL refuses to run as root, so under root it runs as
    its ``postgres`` user, in a folder of its own outside the tests' private temp folder."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.db_port, self.port = free_port(), free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.data = Path(tempfile.mkdtemp(prefix="qrlab-pg-"))
        self._server: subprocess.Popen | None = None

    def _as_postgres(self, *command: str) -> list[str]:
        return ["runuser", "-u", "postgres", "--", *command] if os.getuid() == 0 else list(command)

    def start(self) -> None:
        if os.getuid() == 0:
            shutil.chown(self.data, "postgres")
        pg = self.data / "pg"
        run = dict(check=True, capture_output=True)
        subprocess.run(self._as_postgres(str(POSTGRES_BIN / "initdb"), "-D", str(pg)), **run)
        options = f"-p {self.db_port} -k {self.data} -c listen_addresses=127.0.0.1"
        ctl = [str(POSTGRES_BIN / "pg_ctl"), "-D", str(pg), "-o", options, "-w"]
        log = self.data / "postgres.log"
        subprocess.run(self._as_postgres(*ctl, "-l", str(log), "start"), **run)
        createdb = [str(POSTGRES_BIN / "createdb"), "-h", "127.0.0.1", "-p", str(self.db_port)]
        subprocess.run(self._as_postgres(*createdb, "mlflow"), **run)
        user = "postgres" if os.getuid() == 0 else os.environ.get("USER", "postgres")
        store = f"postgresql+psycopg://{user}@127.0.0.1:{self.db_port}/mlflow"
        server_log = self.root / "mlflow-server.log"
        command = [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", store]
        command += ["--artifacts-destination", str(self.root / "artifacts")]
        command += ["--host", "127.0.0.1", "--port", str(self.port), "--workers", "2"]
        self._server = subprocess.Popen(
            command,
            stdout=server_log.open("w"),
            stderr=subprocess.STDOUT,
            env={**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"},
            start_new_session=True,
        )
        wait_for(self._healthy, "mlflow server", timeout=120, log=server_log)

    def _healthy(self) -> bool:
        if self._server is not None and self._server.poll() is not None:
            raise RuntimeError("mlflow server exited")
        try:
            with urllib.request.urlopen(self.uri + "/health", timeout=2) as answer:
                return answer.status == 200
        except OSError:
            return False

    def stop(self) -> None:
        if self._server is not None:
            os.killpg(self._server.pid, 15)
            self._server.wait(timeout=30)
        ctl = [str(POSTGRES_BIN / "pg_ctl"), "-D", str(self.data / "pg"), "-m", "fast", "stop"]
        subprocess.run(self._as_postgres(*ctl), capture_output=True)
        shutil.rmtree(self.data, ignore_errors=True)


@contextmanager
def tracking_server(root: Path) -> Iterator[TrackingServer]:
    """A running :class:`TrackingServer` in ``root``, stopped afterwards."""
    require(("runuser", str(POSTGRES_BIN / "initdb")), "postgresql")
    server = TrackingServer(root)
    try:
        server.start()
        yield server
    finally:
        server.stop()
