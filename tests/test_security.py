"""A secured bus, and a coordinator that cannot be fooled, crashed or stalled by messages.

TLS certificates are made by each test with the `openssl` command (skipped without it);
user/password uses a dictionary file. All on loopback with free ports. The coordinator
is a real process; the clients are real Zenoh sessions.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import msgspec
import pytest
import zenoh

from cornerfarm.common import messages as m
from cornerfarm.common.bus import BusConfig, open_session, reply_payload
from cornerfarm.common.errors import BusError
from cornerfarm.common.keys import Keys

from .farmkit import (
    INTERRUPTED,
    cornerfarm,
    db_value,
    free_port,
    logs,
    result_for,
    start_coordinator,
    start_worker,
    stop,
    wait_for,
    write_campaign,
)

KEYS = Keys()
USERS = {"coordinator": "c0ord-secret", "worker": "w0rker-secret", "laptop": "l4ptop-secret"}


def summary(session: zenoh.Session) -> dict:
    (reply,) = list(session.get(KEYS.progress_summary, timeout=10))
    return json.loads(reply_payload(reply))


# -- certificates -----------------------------------------------------------------------
def openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=30)


def make_ca(directory: Path, name: str) -> None:
    openssl(
        "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
        "-keyout", f"{name}.key", "-out", f"{name}.pem", "-days", "2", "-subj", f"/CN={name}",
        cwd=directory,
    )  # fmt: skip


def make_cert(directory: Path, name: str, ca: str) -> None:
    """A certificate for 127.0.0.1 and localhost, signed by `ca`."""
    (directory / f"{name}.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    openssl(
        "req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
        "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", "/CN=localhost",
        cwd=directory,
    )  # fmt: skip
    openssl(
        "x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key",
        "-CAcreateserial", "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext",
        cwd=directory,
    )  # fmt: skip


@pytest.fixture
def pki(tmp_path: Path) -> Path:
    """A farm CA with the coordinator's certificate, and a rogue CA with its own."""
    if shutil.which("openssl") is None:
        pytest.skip("the openssl command is needed to make test certificates")
    directory = tmp_path / "pki"
    directory.mkdir()
    make_ca(directory, "ca")
    make_cert(directory, "coordinator", "ca")
    make_ca(directory, "rogue-ca")
    make_cert(directory, "rogue", "rogue-ca")
    return directory


def tls_listen(pki: Path) -> dict[str, str]:
    return {
        "transport/link/tls/listen_private_key": str(pki / "coordinator.key"),
        "transport/link/tls/listen_certificate": str(pki / "coordinator.pem"),
    }


def users_file(tmp: Path) -> Path:
    path = tmp / "users.txt"
    path.write_text("".join(f"{user}:{password}\n" for user, password in USERS.items()))
    path.chmod(0o600)
    return path


def credentials(user: str, password: str) -> dict[str, str]:
    return {"transport/auth/usrpwd/user": user, "transport/auth/usrpwd/password": password}


# -- user/password ----------------------------------------------------------------------
@pytest.fixture
def password_farm(tmp_path: Path):
    port = free_port()
    bus = {
        "listen": [f"tcp/127.0.0.1:{port}"],
        "zenoh": {
            "transport/auth/usrpwd/dictionary_file": str(users_file(tmp_path)),
            **credentials("coordinator", USERS["coordinator"]),
        },
    }
    campaign = write_campaign(tmp_path, port, extra={"bus": bus})
    coordinator = start_coordinator(campaign, tmp_path, "--serve")
    yield f"tcp/127.0.0.1:{port}", coordinator
    stop(coordinator)


@pytest.mark.parametrize(
    ("given", "connects"),
    [
        ({}, False),
        (credentials("worker", "guess"), False),
        (credentials("nobody", USERS["worker"]), False),
        (credentials("worker", ""), False),
        (credentials("worker", USERS["worker"]), True),
        (credentials("laptop", USERS["laptop"]), True),
    ],
)
def test_only_clients_with_credentials_join_the_bus(password_farm, given, connects) -> None:
    endpoint, coordinator = password_farm
    bus = BusConfig(mode="client", connect=(endpoint,), overrides=given)
    if not connects:
        with pytest.raises(BusError, match="credentials"):
            open_session(bus)
        assert coordinator.poll() is None
        return
    with open_session(bus) as session:
        assert summary(session)["campaign"] == "farmtest"


def test_a_refused_client_cannot_publish_and_the_cli_says_why(password_farm) -> None:
    endpoint, coordinator = password_farm
    assert coordinator.poll() is None
    done = subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", "monitor", "--once", "--connect", endpoint],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode != 0
    assert "credentials" in done.stderr
    good = BusConfig(
        mode="client", connect=(endpoint,), overrides=credentials("laptop", USERS["laptop"])
    )
    with open_session(good) as session:
        before = summary(session)["rejected"]
    with pytest.raises(BusError):
        open_session(BusConfig(mode="client", connect=(endpoint,)))
    with open_session(good) as session:
        assert summary(session)["rejected"] == before  # nothing reached it


# -- TLS --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("client", "scheme", "connects"),
    [
        ("farm-ca", "tls", True),
        ("no-ca", "tls", False),
        ("rogue-ca", "tls", False),
        ("farm-ca", "tcp", False),
    ],
)
def test_tls_bus_admits_only_clients_that_trust_the_farm_ca(
    tmp_path: Path, pki: Path, client: str, scheme: str, connects: bool
) -> None:
    port = free_port()
    bus = {"listen": [f"tls/127.0.0.1:{port}"], "zenoh": tls_listen(pki)}
    campaign = write_campaign(tmp_path, port, extra={"bus": bus})
    coordinator = start_coordinator(campaign, tmp_path, "--serve")
    roots = {"farm-ca": pki / "ca.pem", "rogue-ca": pki / "rogue-ca.pem"}
    overrides = (
        {"transport/link/tls/root_ca_certificate": str(roots[client])} if client in roots else {}
    )
    bus_config = BusConfig(
        mode="client", connect=(f"{scheme}/127.0.0.1:{port}",), overrides=overrides
    )
    try:
        if connects:
            with open_session(bus_config) as session:
                assert summary(session)["campaign"] == "farmtest"
        else:
            with pytest.raises(BusError):
                open_session(bus_config)
        assert coordinator.poll() is None
    finally:
        assert stop(coordinator) == INTERRUPTED


def test_secured_farm_runs_a_campaign_over_tls_with_passwords(tmp_path: Path, pki: Path) -> None:
    """The README's secured set-up: Zenoh config files for the coordinator and the worker."""
    port = free_port()
    router = {
        "transport": {
            "link": {
                "tls": {
                    "listen_private_key": str(pki / "coordinator.key"),
                    "listen_certificate": str(pki / "coordinator.pem"),
                }
            },
            "auth": {"usrpwd": {"dictionary_file": str(users_file(tmp_path))}},
        }
    }
    (tmp_path / "coordinator.json5").write_text(json.dumps(router, indent=2))
    client = {
        "transport": {
            "link": {"tls": {"root_ca_certificate": str(pki / "ca.pem")}},
            "auth": {"usrpwd": {"user": "worker", "password": USERS["worker"]}},
        }
    }
    (tmp_path / "worker.json5").write_text(json.dumps(client, indent=2))
    bus = {"listen": [f"tls/127.0.0.1:{port}"], "zenoh_config": "coordinator.json5"}
    campaign = write_campaign(tmp_path, port, extra={"bus": bus})
    coordinator = start_coordinator(campaign, tmp_path)
    worker = cornerfarm(
        "worker",
        "--connect",
        f"tls/127.0.0.1:{port}",
        "--zenoh-config",
        str(tmp_path / "worker.json5"),
        "--id",
        "secure-w",
        "--slots",
        "2",
        "--exit-when-done",
        "--spool",
        str(tmp_path / "spool.db"),
        log=tmp_path / "secure-w.log",
    )
    intruder = start_worker(port, tmp_path, "intruder", "--exit-when-done")  # plain tcp
    assert coordinator.wait(timeout=120) == 0, logs(tmp_path)
    assert worker.wait(timeout=60) == 0, logs(tmp_path)
    db = tmp_path / "farm.db"
    assert db_value(db, "SELECT COUNT(DISTINCT worker) FROM ledger") == 1
    assert db_value(db, "SELECT worker FROM ledger LIMIT 1") == "secure-w"
    assert intruder.poll() is None, "the intruder keeps knocking"
    stop(intruder)


# -- results that must not count --------------------------------------------------------
def deliver(session: zenoh.Session, result: m.Result) -> m.Ack:
    (reply,) = list(session.get(KEYS.results(result.worker), payload=m.encode(result), timeout=10))
    return m.decode(reply_payload(reply), m.Ack)


def take_job(session: zenoh.Session, worker: str) -> m.Job:
    request = m.encode(m.JobRequest(worker, 1, ["synthetic"]))
    (reply,) = list(session.get(KEYS.jobs(worker), payload=request, timeout=10))
    return m.job_from_dict(m.decode(reply_payload(reply), m.JobBatch).jobs[0])


def test_result_for_a_job_leased_to_another_worker_is_rejected_and_counted(
    tmp_path: Path,
) -> None:
    port = free_port()
    campaign = write_campaign(tmp_path, port)
    coordinator = start_coordinator(campaign, tmp_path)
    db = tmp_path / "farm.db"
    try:
        with open_session(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))) as s:
            token = s.liveliness().declare_token(KEYS.worker_token("honest"))
            job = take_job(s, "honest")
            forged = {
                "another worker's name": result_for(job, "intruder", k=37),
                "the next attempt": msgspec.structs.replace(
                    result_for(job, "honest", k=37), attempt=job.attempt + 1
                ),
            }
            for what, result in forged.items():
                ack = deliver(s, result)
                assert ack.status == "rejected", what
            assert db_value(db, "SELECT COUNT(*) FROM ledger") == 0
            assert summary(s)["rejected"] == len(forged)
            assert deliver(s, result_for(job, "honest")).status == "folded"
            assert db_value(db, "SELECT k FROM ledger") == 9
            token.undeclare()
    finally:
        assert stop(coordinator) == INTERRUPTED


def test_results_after_the_campaign_finished_are_rejected_and_counted(tmp_path: Path) -> None:
    port = free_port()
    campaign = write_campaign(tmp_path, port, lease_s=1.0)
    coordinator = start_coordinator(campaign, tmp_path, "--serve")
    db = tmp_path / "farm.db"
    try:
        with open_session(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))) as s:
            token = s.liveliness().declare_token(KEYS.worker_token("late"))
            late_job = take_job(s, "late")  # taken, never played in time
            worker = start_worker(port, tmp_path, "w0", "--slots", "2")
            wait_for(lambda: summary(s)["finished"], 90, "the campaign's end")
            folded = db_value(db, "SELECT COUNT(*) FROM ledger")
            rejected = summary(s)["rejected"]
            done_job = db_value(db, "SELECT job_id FROM ledger LIMIT 1")
            done_attempt = db_value(db, "SELECT attempt FROM ledger LIMIT 1")
            replay = msgspec.structs.replace(
                result_for(late_job, "w0"), job_id=done_job, attempt=done_attempt
            )
            acks = [deliver(s, result_for(late_job, "late")), deliver(s, replay)]
            # The late job's lease ran out: it was re-issued (and perhaps folded by w0) or
            # dropped when its cluster finished. Either way its result must not count.
            assert acks[0].status in ("rejected", "duplicate"), acks
            assert acks[1].status == "duplicate", acks
            assert db_value(db, "SELECT COUNT(*) FROM ledger") == folded
            assert summary(s)["rejected"] == rejected + 2
            token.undeclare()
            stop(worker)
    finally:
        assert stop(coordinator) == 0  # it had finished


# -- messages that must not crash or stall ----------------------------------------------
LIMIT = m.MAX_MESSAGE_BYTES
STALL_S = 1.0
"""Twenty hostile messages must not keep the coordinator from answering longer than this."""
MAX_RENEWAL = m.encode(m.LeaseRenewal("flood", [[f"j{i:07d}", 1] for i in range(70_000)]))
assert len(MAX_RENEWAL) < LIMIT


@pytest.mark.parametrize(
    ("key", "payload", "what"),
    [
        ("results", b"\x00" * (LIMIT + 1), "a result over the size limit"),
        ("jobs", b"\x00" * (4 * LIMIT), "a job request of 4 MiB"),
        ("results", b"\x91" * 200_000 + b"\xc0", "a nesting bomb"),
        ("results", b"\xdb\xff\xff\xff\xf0abc", "a string claiming 4 GiB"),
        ("renew", b"\x00" * (LIMIT + 1), "a renewal over the size limit"),
        ("renew", MAX_RENEWAL, "a renewal of 70,000 jobs, just under the size limit"),
    ],
)
def test_oversized_and_malformed_messages_neither_crash_nor_stall_the_coordinator(
    tmp_path: Path, key: str, payload: bytes, what: str
) -> None:
    port = free_port()
    campaign = write_campaign(tmp_path, port)
    coordinator = start_coordinator(campaign, tmp_path)
    repeats = 20
    try:
        with open_session(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))) as s:
            started = time.monotonic()
            for _ in range(repeats):
                if key == "renew":
                    s.put(
                        KEYS.renew("intruder"),
                        payload,
                        congestion_control=zenoh.CongestionControl.BLOCK,
                    )
                else:
                    assert [
                        reply_payload(r)
                        for r in s.get(f"cornerfarm/{key}/intruder", payload=payload, timeout=10)
                    ] == [None]
            # A maximal renewal may be applied (it names nobody's jobs) or refused whole.
            counts = {0, repeats} if payload is MAX_RENEWAL else {repeats}
            wait_for(lambda: summary(s)["rejected"] in counts, 10, f"{what}: rejections")
            summary(s)
            answered_after = time.monotonic() - started
            assert answered_after < STALL_S, f"{what}: the coordinator took {answered_after:.1f} s"
            assert coordinator.poll() is None
    finally:
        assert stop(coordinator) == INTERRUPTED
