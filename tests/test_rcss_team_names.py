"""The start-up race of a real game, reproduced: the server's reply to `(team_names)`
comes cycles after it was asked (as on a machine busy with other games). A real
rcssserver, two teams' goalies (plain UDP clients of its player port), and a real UDP
relay between the trainer and the server's trainer port that holds that reply back for
a few cycles. Asking once and reading one cycle later finds no team; the bounded wait
finds both (skipped without rcssserver)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import threading
from pathlib import Path

import pytest

from cornerfarm.worker.rcss.ports import lease_ports
from cornerfarm.worker.rcss.server import ServerSettings, server_command, server_env
from cornerfarm.worker.rcss.startup import team_names
from cornerfarm.worker.rcss.trainer import Trainer

SERVER = os.environ.get("CORNERFARM_RCSSSERVER") or shutil.which("rcssserver")
pytestmark = [
    pytest.mark.rcss,
    pytest.mark.skipif(
        not SERVER, reason="no rcssserver (set CORNERFARM_RCSSSERVER or put it on PATH)"
    ),
]
HELD_CYCLES = 4
"""Cycles (`(think)` messages) the relay holds the reply to `(team_names)` back."""


class Relay(threading.Thread):
    """Forwards UDP between the trainer and the server; holds back the server's
    `(ok team_names ...)` until HELD_CYCLES more `(think)`s have gone by."""

    def __init__(self, server: tuple[str, int]) -> None:
        super().__init__(daemon=True)
        self.server = server
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.trainer: tuple[str, int] | None = None
        self.server_side: tuple[str, int] | None = None
        self.held: list[tuple[int, bytes]] = []
        self.held_back = 0
        self.stop = threading.Event()

    def run(self) -> None:
        import select

        while not self.stop.is_set():
            ready, _, _ = select.select([self.front, self.back], [], [], 0.1)
            for sock in ready:
                data, address = sock.recvfrom(65536)
                if sock is self.front:
                    self.trainer = address
                    self.back.sendto(data, self.server_side or self.server)
                    continue
                self.server_side = address  # the server answers from a port of its own
                if data.startswith(b"(ok team_names"):
                    self.held.append((HELD_CYCLES, data))
                    self.held_back += 1
                    continue
                if data.startswith(b"(think)"):
                    due = [d for n, d in self.held if n <= 1]
                    self.held = [(n - 1, d) for n, d in self.held if n > 1]
                    for late in due:
                        assert self.trainer is not None
                        self.front.sendto(late, self.trainer)
                if self.trainer is not None:
                    self.front.sendto(data, self.trainer)


@pytest.fixture
def served(tmp_path: Path):  # type: ignore[no-untyped-def]
    lease = lease_ports(16500)
    ports = lease.triple
    settings = ServerSettings(binary=str(SERVER), ports=ports, log_dir=Path("."), seed=1)
    server = subprocess.Popen(
        server_command(settings), cwd=tmp_path, env=server_env(tmp_path / "home", dict(os.environ)),
        stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    relay = Relay(("127.0.0.1", ports.coach_port))
    relay.start()
    goalies = []
    try:
        trainer = Trainer("127.0.0.1", relay.port)
        trainer.connect(10.0)
        for team in ("Alpha", "Beta"):  # a goalie of each team: the server names both
            goalie = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            goalie.sendto(f"(init {team} (version 16) (goalie))".encode() + b"\0",
                          ("127.0.0.1", ports.port))  # fmt: skip
            goalies.append(goalie)
        for _ in range(5):
            trainer.next_cycle()
            trainer.done()
        yield trainer, relay
    finally:
        relay.stop.set()
        for goalie in goalies:
            goalie.close()
        server.kill()
        server.wait(timeout=10)
        lease.release()


def test_a_late_team_names_reply_is_waited_for(served) -> None:  # type: ignore[no-untyped-def]
    trainer, relay = served
    # what a game did before: ask, read one cycle later
    trainer.send("(team_names)")
    trainer.done()
    trainer.next_cycle()
    assert trainer.observer.team_names == {}  # the race: no team named yet
    # the bounded wait: asked again every few cycles, read every cycle
    names = team_names(trainer, health=lambda: None, cycles=40, every=10)
    assert names == {"l": "Alpha", "r": "Beta"}
    assert relay.held_back >= 1  # the reply did come late
