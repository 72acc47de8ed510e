"""Roles on the bus: `cornerfarm acl` writes the coordinator's access control and users
file from a roster, and a real coordinator (the Zenoh router) enforces it.

Each role's clients are real Zenoh sessions with user/password: a monitor reads the
progress and the table but its job requests, results, renewals and spoofed progress
never reach the coordinator (its counters stay at zero); a selector client only queries
the Selector; a worker tied to a host cannot speak for another; and the farm still runs
end to end with the generated configuration.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
import zenoh

from cornerfarm.common import messages as m
from cornerfarm.common.bus import BusConfig, open_session, reply_payload
from cornerfarm.common.errors import ConfigError
from cornerfarm.common.keys import Keys
from cornerfarm.common.roster import MESSAGES, Role, access_control, load_roster

from .farmkit import (
    cornerfarm,
    db_value,
    free_port,
    logs,
    start_coordinator,
    start_worker,
    stop,
    wait_for,
    write_campaign,
)

KEYS = Keys()
ROSTER = {
    "users": {
        "boss": "coordinator",
        "workers": "worker",
        "pc07": {"role": "worker", "host": True},
        "laptop": "monitor",
        "team": "selector",
    }
}


def _acl(tmp_path: Path, roster: object = ROSTER) -> subprocess.CompletedProcess[str]:
    path = tmp_path / "roster.yaml"
    path.write_text(roster if isinstance(roster, str) else yaml.safe_dump(roster))
    return subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", "acl", str(path),
         "--config", str(tmp_path / "coordinator.json5"), "--users", str(tmp_path / "users.txt"),
         "--clients", str(tmp_path / "clients")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip


@pytest.fixture
def farm(tmp_path: Path):
    """A coordinator (--serve: the Selector too) on the configuration `acl` wrote."""
    done = _acl(tmp_path)
    assert done.returncode == 0, done.stderr
    port = free_port()
    bus = {"listen": [f"tcp/127.0.0.1:{port}"], "zenoh_config": "coordinator.json5"}
    campaign = write_campaign(tmp_path, port, duration_s=0.05, extra={"bus": bus})
    coordinator = start_coordinator(campaign, tmp_path, "--serve")
    yield tmp_path, port, coordinator
    stop(coordinator)


def _session(tmp_path: Path, port: int, user: str) -> zenoh.Session:
    bus = BusConfig(
        connect=(f"tcp/127.0.0.1:{port}",), config_file=tmp_path / "clients" / f"{user}.json5"
    )
    return open_session(bus)


def _replies(session: zenoh.Session, key: str, payload: bytes | None = None) -> list:
    return [reply_payload(r) for r in session.get(key, payload=payload, timeout=2.0)]


def _summary(tmp_path: Path, port: int) -> dict:
    with _session(tmp_path, port, "laptop") as laptop:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            for body in _replies(laptop, KEYS.progress_summary):
                if body is not None:
                    return json.loads(body)
            time.sleep(0.2)
    raise AssertionError("no progress summary for the monitor")


def test_the_roster_gives_each_role_only_its_rules() -> None:
    roster = load_roster(Path(__file__).with_name("fixtures") / "roster.yaml")
    block = access_control(roster)
    assert block["enabled"] is True and block["default_permission"] == "deny"
    kinds = {kind for rule in block["rules"] for kind in rule["messages"]}
    assert kinds <= set(MESSAGES)
    by_group = {p["id"]: p for p in block["policies"]}
    monitor = [r for r in block["rules"] if r["id"] in by_group["monitor"]["rules"]]
    assert all(
        r["flows"] == ["egress"] for r in monitor if {"put", "reply"} & set(r["messages"])
    ), "a monitor receives puts and replies; it never sends them"
    host = [r for r in block["rules"] if r["id"] in by_group["worker@pc07"]["rules"]]
    keys = {k for r in host for k in r["key_exprs"]}
    assert "cornerfarm/jobs/pc07-$*" in keys and "cornerfarm/jobs/*" not in keys
    assert {m.role for m in roster.members} == set(Role)


@pytest.mark.parametrize(
    ("roster", "expected"),
    [
        ("users: {x: admin}\n", "roster.yaml:1: key 'users.x.role': role 'admin' does not exist"),
        ("users:\n  a: worker\n  a: monitor\n", "roster.yaml:3: key 'users.a'"),
        ("users: {'a b': worker}\n", "a user name is 1 to 64 letters"),
        ("users: {m: {role: monitor, host: true}}\n", "only a worker user has a host"),
        ("users: {w: {role: worker, host: 'a/b'}}\n", "expected a host name or true"),
        ("users: {pc01: {role: worker, host: true}, pc01-2: {role: worker, host: true}}\n",
         "hosts 'pc01' and 'pc01-2' overlap"),
        ("users: {w: {role: worker, password: ''}}\n", "expected one line of 1 to 256"),
        ("users: {}\n", "expected a mapping of users"),
        ("users: {w: worker}\nprefix: 'a b'\n", "expected key chunks such as 'cornerfarm'"),
        ("users: {w: worker}\nextra: 1\n", "unknown key; accepted: prefix, users"),
    ],
)  # fmt: skip
def test_a_bad_roster_is_named_item_by_item_and_writes_nothing(
    tmp_path: Path, roster: str, expected: str
) -> None:
    done = _acl(tmp_path, roster)
    assert done.returncode == 3, done.stderr
    assert expected in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "coordinator.json5").exists() and not (tmp_path / "users.txt").exists()
    with pytest.raises(ConfigError):
        load_roster(tmp_path / "roster.yaml")


def test_passwords_are_kept_across_runs_and_the_secrets_are_private(tmp_path: Path) -> None:
    assert _acl(tmp_path).returncode == 0
    first = (tmp_path / "users.txt").read_text()
    again = _acl(tmp_path)
    assert again.returncode == 0 and "0 new passwords" in again.stderr
    assert (tmp_path / "users.txt").read_text() == first
    assert (tmp_path / "users.txt").stat().st_mode & 0o077 == 0
    assert (tmp_path / "clients" / "laptop.json5").stat().st_mode & 0o077 == 0
    assert len({line.split(":", 1)[1] for line in first.splitlines()}) == 5


def test_a_monitor_reads_but_nothing_it_sends_reaches_the_coordinator(farm) -> None:
    tmp_path, port, coordinator = farm
    with _session(tmp_path, port, "laptop") as laptop:
        heard: list[str] = []
        sub = laptop.declare_subscriber(KEYS.progress_all, lambda s: heard.append(str(s.key_expr)))
        wait_for(lambda: KEYS.progress_summary in heard, 10, "the progress topics")
        assert any(r is not None for r in _replies(laptop, KEYS.table))
        request = m.encode(m.JobRequest("spy", 4, ["synthetic"]))
        result = m.encode(m.Result("j0000000", 1, "farmtest", "A", "F1", "a1", True, 37, 37,
                                   {"goal": 37}, "spy"))  # fmt: skip
        for key, payload in (
            (KEYS.jobs("spy"), request),
            (KEYS.jobs("spy"), b"\xc1 not a message"),
            (KEYS.results("spy"), result),
            (KEYS.results("spy"), b"\xc1"),
        ):
            assert _replies(laptop, key, payload) == [], key
        laptop.put(KEYS.renew("spy"), m.encode(m.LeaseRenewal("spy", [("j0000000", 1)])))
        laptop.put(KEYS.renew("spy"), b"\xc1 junk")
        laptop.put(KEYS.worker_state("spy"), b'{"worker": "spy", "state": "running", "slots": 9}')
        fake = {"campaign": "farmtest", "finished": True, "games_done": 999}
        laptop.put(KEYS.progress_summary, json.dumps(fake))
        time.sleep(1.5)  # a second of progress: anything that reached would show by now
        sub.undeclare()
    summary = _summary(tmp_path, port)
    assert summary["rejected"] == 0 and summary["games_done"] == 0 and not summary["finished"]
    assert "spy" not in (tmp_path / "coordinator.log").read_text()
    assert db_value(tmp_path / "farm.db", "SELECT COUNT(*) FROM jobs WHERE worker = 'spy'") == 0
    assert coordinator.poll() is None


def test_a_selector_client_only_queries_the_selector(farm) -> None:
    tmp_path, port, _ = farm
    with _session(tmp_path, port, "team") as team:
        heard: list[str] = []
        team.declare_subscriber(KEYS.progress_all, lambda s: heard.append(str(s.key_expr)))
        # Answered (no cluster is decided yet: an error reply that says so).
        assert _replies(team, f"{KEYS.select}?team=a1") == [None]
        assert _replies(team, KEYS.table) == []
        assert _replies(team, KEYS.progress_summary) == []
        assert (
            _replies(team, KEYS.jobs("team"), m.encode(m.JobRequest("team", 1, ["synthetic"])))
            == []
        )
        time.sleep(1.5)
        assert heard == []
    assert _summary(tmp_path, port)["rejected"] == 1
    rejected = db_value(tmp_path / "farm.db", "SELECT group_concat(DISTINCT key) FROM rejections")
    assert rejected == "select"  # the Selector's own refusal: it reached the Selector alone


def test_a_worker_tied_to_a_host_cannot_speak_for_another(farm) -> None:
    tmp_path, port, _ = farm
    with _session(tmp_path, port, "laptop") as laptop, _session(tmp_path, port, "pc07") as pc07:
        states: list[str] = []
        laptop.declare_subscriber(KEYS.worker_state("*"), lambda s: states.append(str(s.key_expr)))
        time.sleep(0.5)
        for worker in ("pc07-1", "lab-pc01-99", "pc070-1"):
            status = m.WorkerStatus(worker, m.WorkerState.RUNNING, 1)
            pc07.put(KEYS.worker_state(worker), m.encode_status(status))
        asked = {
            worker: _replies(pc07, KEYS.jobs(worker), m.encode(m.JobRequest(worker, 0, [])))
            for worker in ("pc07-1", "lab-pc01-99")
        }
        wait_for(lambda: KEYS.worker_state("pc07-1") in states, 10, "pc07-1's own state")
        time.sleep(1.0)
    assert states == [KEYS.worker_state("pc07-1")]
    assert len(asked["pc07-1"]) == 1 and asked["pc07-1"][0] is not None
    assert asked["lab-pc01-99"] == []
    assert _summary(tmp_path, port)["rejected"] == 0


def test_the_farm_runs_end_to_end_with_the_generated_configuration(farm) -> None:
    tmp_path, port, coordinator = farm
    workers = [
        start_worker(port, tmp_path, "w1", "--slots", "2", "--exit-when-done",
                     "--zenoh-config", str(tmp_path / "clients" / "workers.json5")),
        start_worker(port, tmp_path, "pc07-1", "--slots", "2", "--exit-when-done",
                     "--zenoh-config", str(tmp_path / "clients" / "pc07.json5")),
    ]  # fmt: skip
    try:
        db = tmp_path / "farm.db"
        wait_for(
            lambda: _summary(tmp_path, port).get("finished") is True, 120, "the campaign's end"
        )
        assert all(w.wait(timeout=60) == 0 for w in workers), logs(tmp_path)
        by = {
            w: db_value(db, "SELECT COUNT(*) FROM ledger WHERE worker = ?", (w,))
            for w in ("w1", "pc07-1")
        }
        assert all(n and n > 0 for n in by.values()), by
        assert _summary(tmp_path, port)["rejected"] == 0
        shown = cornerfarm(
            "monitor", "--connect", f"tcp/127.0.0.1:{port}", "--once", "--json",
            "--zenoh-config", str(tmp_path / "clients" / "laptop.json5"),
            log=tmp_path / "monitor.log",
        )  # fmt: skip
        assert shown.wait(timeout=60) == 0, (tmp_path / "monitor.log").read_text()
        assert coordinator.poll() is None
    finally:
        for w in workers:
            stop(w)


ROUTER = """
import sys, time, zenoh
conf = zenoh.Config.from_file(sys.argv[1])
conf.insert_json5("mode", '"router"')
conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:%s"]' % sys.argv[2])
conf.insert_json5("scouting/multicast/enabled", "false")
with zenoh.open(conf):
    print("router up", flush=True)
    time.sleep(600)
"""


def test_a_coordinator_that_is_a_client_of_the_lab_router_runs_the_farm(tmp_path: Path) -> None:
    """The router is a process of its own with the generated access control; the
    coordinator joins it as user `boss` (role coordinator), a worker as `workers`."""
    assert _acl(tmp_path).returncode == 0
    port = free_port()
    router = subprocess.Popen(
        [sys.executable, "-c", ROUTER, str(tmp_path / "coordinator.json5"), str(port)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert router.stdout is not None and router.stdout.readline().strip() == "router up"
        bus = {
            "mode": "client",
            "connect": [f"tcp/127.0.0.1:{port}"],
            "zenoh_config": "clients/boss.json5",
        }
        campaign = write_campaign(tmp_path, port, duration_s=0.05, extra={"bus": bus})
        coordinator = start_coordinator(campaign, tmp_path)
        client = str(tmp_path / "clients" / "workers.json5")
        worker = start_worker(
            port, tmp_path, "w1", "--slots", "2", "--exit-when-done", "--zenoh-config", client
        )
        assert coordinator.wait(timeout=120) == 0, logs(tmp_path)
        assert worker.wait(timeout=60) == 0, logs(tmp_path)
        assert db_value(tmp_path / "farm.db", "SELECT COUNT(*) FROM rejections") == 0
    finally:
        router.kill()
        router.wait()
