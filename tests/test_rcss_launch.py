"""Launch templates, campaign entries, port triples, process groups and the slot count."""

from __future__ import annotations

import os
import select
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from cornerfarm.common.errors import BackendError, ConfigError
from cornerfarm.worker.rcss.backend import RcssBackend, check_spec
from cornerfarm.worker.rcss.ports import lease_ports
from cornerfarm.worker.rcss.slots import auto_slots, slots_for
from cornerfarm.worker.rcss.teams import ProcessGroup, expand, program_problem

VALUES = {
    "host": "127.0.0.1",
    "port": 16000,
    "team": "Attack",
    "goalie_flag": "-g",
    "formation_dir": "/data/my formations/F1",
    "helios": "/opt/helios",
}


@pytest.mark.parametrize(
    ("template", "expected"),
    [
        (
            "{helios}/sample_player -h {host} -p {port} -t {team} {goalie_flag}",
            ["/opt/helios/sample_player", "-h", "127.0.0.1", "-p", "16000", "-t", "Attack", "-g"],
        ),
        (
            "player --config_dir {formation_dir}",
            ["player", "--config_dir", "/data/my formations/F1"],
        ),
        ("player {goalie_flag} --x", ["player", "-g", "--x"]),
        ("'odd name' --p={port}", ["odd name", "--p=16000"]),
    ],
)
def test_templates_expand_token_by_token(template: str, expected: list[str]) -> None:
    assert expand(template, VALUES) == expected


def test_an_empty_placeholder_drops_out() -> None:
    assert expand("player -t {team} {goalie_flag}", {**VALUES, "goalie_flag": ""}) == [
        "player",
        "-t",
        "Attack",
    ]


@pytest.mark.parametrize(
    ("template", "problem"),
    [
        ("player {prot}", "unknown placeholder {prot}"),
        ("player 'open", "does not split"),
        ("{goalie_flag}", "empty command"),
    ],
)
def test_bad_templates_are_config_errors(template: str, problem: str) -> None:
    with pytest.raises(ConfigError, match=problem):
        expand(template, {**VALUES, "goalie_flag": ""})


def test_program_problems_name_what_is_missing(tmp_path: Path) -> None:
    script = tmp_path / "team.sh"
    script.write_text("#!/bin/sh\n")
    assert program_problem([str(script)]) == f"{script} is not executable"
    script.chmod(0o755)
    assert program_problem([str(script)]) is None
    assert program_problem([str(tmp_path / "absent")]) == f"{tmp_path / 'absent'} does not exist"
    assert program_problem(["no-such-program-here"]) == "'no-such-program-here' is not on PATH"
    assert "not set" in program_problem(["${UNSET_HELIOS}/sample_player"])
    assert program_problem(["sh"]) is None


GOOD_TEAM = {"name": "F1", "formation_dir": "/x/F1", "player": "p -t {team} {goalie_flag}"}


@pytest.mark.parametrize(
    ("kind", "spec", "problem"),
    [
        ("formation", GOOD_TEAM, None),
        ("opponent", {"name": "ZoneA", "cluster": "c1", "formation_file": "/x/a.conf"}, None),
        ("formation", {"name": "F1"}, "needs formation_dir"),
        ("formation", {**GOOD_TEAM, "formation_file": "/y"}, "not both"),
        ("formation", {**GOOD_TEAM, "team": "has space"}, "team name"),
        ("formation", {**GOOD_TEAM, "team": "x" * 16}, "team name"),
        ("formation", {**GOOD_TEAM, "player": "p {port2}"}, "unknown placeholder"),
        ("formation", {**GOOD_TEAM, "colour": "red"}, "unknown key 'colour'"),
        ("formation", {**GOOD_TEAM, "formation_role": "corner.conf"}, "formation_role"),
        ("params", {"corner_side": "alternate", "game_log": True, "time_limit_s": 90}, None),
        ("params", {"corner_side": "left"}, "corner_side"),
        ("params", {"time_limit_s": True}, "time_limit_s: expected"),
        ("params", {"time_limit_s": -1}, "positive"),
        ("params", {"rules": {"capture_grace": 5, "grace": 1}}, "unknown key 'grace'"),
        ("params", {"player": "{h}/p", "vars": {"h": "/opt"}}, None),
        ("params", {"port_base": 80}, "port_base"),
        ("team", {}, "unknown kind"),
    ],
)
def test_check_spec(kind: str, spec: dict, problem: str | None) -> None:
    problems = check_spec(kind, spec)
    if problem is None:
        assert problems == []
    else:
        assert any(problem in p for p in problems), problems


def test_missing_names_the_server_and_the_programs(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("CORNERFARM_RCSSSERVER", raising=False)
    problems = RcssBackend().missing(
        {
            "rcssserver": "/nowhere/rcssserver",
            "player": "/nowhere/sample_player -p {port}",
            "coach": "{helios}/sample_coach",
            "vars": {"helios": "$NO_SUCH_HELIOS_DIR"},
        }
    )
    assert any("/nowhere/rcssserver does not exist" in p for p in problems)
    assert any("player: /nowhere/sample_player does not exist" in p for p in problems)
    assert any("coach" in p and "not set" in p for p in problems)


def test_a_server_that_is_not_rcssserver_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CORNERFARM_RCSSSERVER", "true")
    problems = RcssBackend().missing({})
    assert problems and "printed no version" in problems[0]


def test_port_triples_are_distinct_and_locked(tmp_path: Path) -> None:
    base = 23000 + os.getpid() % 500 * 10
    with lease_ports(base, lock_dir=tmp_path) as a, lease_ports(base, lock_dir=tmp_path) as b:
        assert a.triple.port != b.triple.port
        assert (a.triple.coach_port, a.triple.olcoach_port) == (
            a.triple.port + 1,
            a.triple.port + 2,
        )
        # another process sees both locks and takes a third triple
        code = (
            "import sys; from pathlib import Path; from cornerfarm.worker.rcss.ports import "
            f"lease_ports; print(lease_ports({base}, lock_dir=Path(sys.argv[1])).triple.port)"
        )
        other = subprocess.run(
            [sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, check=True
        )
        assert int(other.stdout) not in (a.triple.port, b.triple.port)
    with lease_ports(base, lock_dir=tmp_path) as again:
        assert again.triple.port == base  # released with the lease


def test_a_bound_port_is_skipped(tmp_path: Path) -> None:
    base = 24000 + os.getpid() % 500 * 10
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("", base + 1))
        with lease_ports(base, lock_dir=tmp_path) as lease:
            assert lease.triple.port == base + 10


def test_no_free_triple_is_a_backend_error(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("", 0))
        port = busy.getsockname()[1]
        with pytest.raises(BackendError, match="no free rcssserver port triple"):
            lease_ports(port, tries=1, lock_dir=tmp_path)


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_the_process_group_takes_grandchildren_with_it(tmp_path: Path) -> None:
    group = ProcessGroup()
    env = dict(os.environ)
    group.start("server", ["sleep", "60"], env=env, cwd=tmp_path, log=tmp_path / "a.log")
    # a team script that forks a player and ignores SIGTERM; it tells the child's pid
    fifo = tmp_path / "child.pid"
    os.mkfifo(fifo)
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
    script = f"trap '' TERM; sleep 60 & echo $! > {fifo}; wait"
    team = group.start("team", ["sh", "-c", script], env=env, cwd=tmp_path, log=tmp_path / "b.log")
    assert os.getpgid(team.pid) == group.pgid
    ready, _, _ = select.select([reader], [], [], 10.0)
    assert ready, "the team script did not report its child"
    child = int(os.read(reader, 64).decode().strip())
    os.close(reader)
    assert alive(child)
    group.kill(grace_s=0.5)
    assert [code for _, code in group.exited()] == [-15, -9]
    assert not alive(child) or Path(f"/proc/{child}/stat").read_text().split()[2] == "Z"


@pytest.mark.parametrize(
    ("cores", "per_game", "slots"),
    [
        (1, 1.2, 1),
        (2, 1.2, 2),
        (3, 1.2, 3),
        (4, 1.2, 4),
        (8, 1.2, 7),
        (16, 1.2, 14),
        (2, 1.6, 2),
        (2, 2.0, 1),
        (0, 1.2, 1),
    ],
)
def test_auto_slots(cores: int, per_game: float, slots: int) -> None:
    assert auto_slots(cores, per_game) == slots


@pytest.mark.parametrize(
    ("cores", "cpu_s", "wall_s", "slots"),
    [(2, 12.5, 12.4, 2), (4, 6.0, 12.0, 8), (8, 24.0, 12.0, 4), (2, 0.0, 0.0, 2)],
)
def test_slots_from_a_measured_game(cores: int, cpu_s: float, wall_s: float, slots: int) -> None:
    """A game that kept c cores busy: ceil(cores / c) at once (the ratio without a figure)."""
    assert slots_for(cores, cpu_s, wall_s) == slots
