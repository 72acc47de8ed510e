"""Workers on Slurm: deploy/slurm/cornerfarm-workers.sbatch as a job array on a real
single-node Slurm (munged, slurmctld and slurmd started here with a minimal
configuration on loopback; skipped, saying why, where Slurm is not installed or this is
not root). A coordinator on loopback, three worker tasks, one told to drain
(`scancel --batch --signal=TERM`) and one cancelled mid-campaign (Slurm signals all its
processes: its games are cut, and handed out again): the campaign ends with every game
counted once."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from .farmkit import (
    db_value,
    free_port,
    ledger_matches_posteriors,
    logs,
    start_coordinator,
    wait_for,
    write_campaign,
)

SCRIPT = Path(__file__).resolve().parent.parent / "deploy" / "slurm" / "cornerfarm-workers.sbatch"
DAEMONS = ("munged", "slurmctld", "slurmd")
CLIENTS = ("sbatch", "scancel", "squeue", "sinfo")


def _find(name: str) -> str | None:
    return shutil.which(name) or shutil.which(name, path="/usr/sbin:/sbin")


def _why_not() -> str | None:
    absent = [n for n in (*DAEMONS, *CLIENTS) if _find(n) is None]
    if absent:
        return f"Slurm is not installed here (no {', '.join(absent)}: Debian's slurm-wlm, munge)"
    if os.geteuid() != 0:
        return "a test Slurm's slurmd must run as root"
    return None


WHY = _why_not()
pytestmark = [pytest.mark.slurm, pytest.mark.skipif(WHY is not None, reason=WHY or "")]


def _config(root: Path, ctld_port: int, slurmd_port: int) -> str:
    host = socket.gethostname().split(".")[0]
    return f"""\
ClusterName=cornerfarm-test
SlurmctldHost={host}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort={ctld_port}
SlurmdPort={slurmd_port}
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={root}/munge/munge.sock
StateSaveLocation={root}/state
SlurmdSpoolDir={root}/spool
SlurmctldPidFile={root}/slurmctld.pid
SlurmdPidFile={root}/slurmd.pid
SlurmctldLogFile={root}/slurmctld.log
SlurmdLogFile={root}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
SchedulerType=sched/builtin
JobCompType=jobcomp/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SlurmdParameters=config_overrides
KillWait=10
NodeName={host} NodeAddr=127.0.0.1 CPUs=6 State=UNKNOWN
PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
"""


@pytest.fixture(scope="module")
def slurm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    """A running one-node Slurm; yields the environment its commands need."""
    root = tmp_path_factory.mktemp("slurm")
    for name in ("state", "spool", "munge"):
        (root / name).mkdir()
    (root / "munge").chmod(0o711)
    key = root / "munge" / "munge.key"
    key.write_bytes(os.urandom(1024))
    key.chmod(0o600)
    conf = root / "slurm.conf"
    conf.write_text(_config(root, free_port(), free_port()))
    env = {**os.environ, "SLURM_CONF": str(conf)}
    daemons = [
        subprocess.Popen(
            [
                _find("munged"),
                "-F",
                "-f",
                f"--socket={root}/munge/munge.sock",
                f"--key-file={key}",
                f"--pid-file={root}/munge/munged.pid",
                f"--seed-file={root}/munge/seed",
                f"--log-file={root}/munge/munged.log",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        ),
    ]
    time.sleep(0.5)
    for command in ([_find("slurmctld"), "-D", "-i"], [_find("slurmd"), "-D"]):
        out = open(root / f"{Path(command[0]).name}.out", "wb")  # noqa: SIM115
        daemons.append(
            subprocess.Popen(
                command, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
            )
        )
        time.sleep(1.0)
    try:
        wait_for(lambda: b"idle" in _run(["sinfo", "-h", "-o", "%t"], env).stdout, 30,
                 "the test Slurm's node to be idle", interval=0.5)  # fmt: skip
        yield env
    finally:
        subprocess.run([_find("scancel"), "--full", "-u", "root"], env=env, check=False,
                       capture_output=True)  # fmt: skip
        for daemon in reversed(daemons):
            daemon.terminate()
            try:
                daemon.wait(timeout=10)
            except subprocess.TimeoutExpired:
                daemon.kill()


def _run(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[bytes]:
    command = [_find(args[0]) or args[0], *args[1:]]
    return subprocess.run(command, env=env, capture_output=True, timeout=30, check=False)


def _tasks(env: dict[str, str], job: str) -> dict[str, str]:
    """Array task id -> state, of the job's tasks still known to squeue."""
    out = _run(["squeue", "-h", "-r", "-j", job, "-o", "%K %T"], env).stdout.decode()
    return dict(line.split() for line in out.splitlines() if line.strip())


def test_a_job_array_of_workers_plays_a_campaign_to_its_end(
    slurm: dict[str, str], tmp_path: Path
) -> None:
    port = free_port()
    rates = {f"t{i}": {"F1": 0.30, "F2": 0.34} for i in range(4)}
    campaign = write_campaign(
        tmp_path, port, duration_s=0.4, rates=rates, lease_s=5.0,
        decision={"block_games": 20, "max_games": 160},
    )  # fmt: skip
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(campaign, tmp_path)
    env = {
        **slurm,
        "CORNERFARM_CONNECT": f"tcp/127.0.0.1:{port}",
        "CORNERFARM_BACKEND": "synthetic",
        "CORNERFARM_BIN": str(Path(sys.executable).parent / "cornerfarm"),
        "CORNERFARM_SPOOL_DIR": str(tmp_path / "spools"),
        "CORNERFARM_WORKER_ARGS": "-v",
    }
    submitted = _run(
        ["sbatch", "--parsable", "--array=0-2", "--cpus-per-task=2", "--chdir", str(tmp_path),
         f"--output={tmp_path}/w-%a.log", str(SCRIPT)], env,
    )  # fmt: skip
    assert submitted.returncode == 0, submitted.stderr.decode()
    job = submitted.stdout.decode().strip().split(";")[0]
    try:
        wait_for(lambda: len(_tasks(env, job)) == 3 and set(_tasks(env, job).values()) ==
                 {"RUNNING"}, 60, "three running worker tasks", interval=0.5)  # fmt: skip
        wait_for(lambda: (db_value(db, "SELECT COUNT(*) FROM ledger") or 0) >= 6, 60,
                 "six folded games", interval=0.2)  # fmt: skip
        # task 1 is told to stop (SIGTERM to its batch shell, the worker: it drains); task
        # 2 is cancelled (Slurm signals every process of it: its games are cut short)
        drain = ["scancel", "--batch", "--signal=TERM", f"{job}_1"]
        assert _run(drain, env).returncode == 0
        leased = f"SELECT COUNT(*) FROM jobs WHERE state = 'leased' AND worker = 'slurm-{job}-2'"
        wait_for(lambda: (db_value(db, leased) or 0) > 0, 30, "games leased to task 2")
        assert _run(["scancel", f"{job}_2"], env).returncode == 0
        assert coordinator.wait(timeout=240) == 0, logs(tmp_path)
        wait_for(lambda: not _tasks(env, job), 60, "the array's tasks to end", interval=0.5)
    finally:
        _run(["scancel", job], env)
        if coordinator.poll() is None:
            coordinator.kill()
    said = {i: (tmp_path / f"w-{i}.log").read_text() for i in range(3)}
    assert f"slurm-{job}-0" in said[0] and "2 slots" in said[0]
    assert "draining" in said[1]  # no new game, the running ones delivered
    assert "failed" not in said[1] and "stopped (" in said[1]
    coordinator_log = (tmp_path / "coordinator.log").read_text()
    cut = [line for line in said[2].splitlines() if "failed after" in line]
    assert cut, said[2]  # its games were cut, and said so: re-issued at once
    assert "retrying" in coordinator_log
    # every game counted once: one ledger row per done job, the posteriors its sums
    done = db_value(db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'")
    assert db_value(db, "SELECT COUNT(*) FROM ledger") == done
    assert db_value(db, "SELECT COUNT(DISTINCT job_id) FROM ledger") == done
    assert ledger_matches_posteriors(db)
    again = "SELECT COUNT(*) FROM jobs WHERE attempt > 1 AND state = 'done'"
    assert (db_value(db, again) or 0) > 0  # the killed task's games, played by another
    workers = {w for (w,) in _rows(db, "SELECT DISTINCT worker FROM ledger")}
    assert f"slurm-{job}-0" in workers


def _rows(db: Path, sql: str) -> list[tuple]:
    import sqlite3

    with sqlite3.connect(db) as conn:
        return conn.execute(sql).fetchall()
