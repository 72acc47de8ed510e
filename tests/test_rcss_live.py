"""The live Selector on a real rcssserver match (skipped when rcssserver or the logs are absent).

A real corner-kick game with helios-base teams is played by the worker's rcss backend;
`cornerfarm select --live` watches it as a monitor, and so does the test, which notes
when each corner kick is taken. The opponent (its defence staged with the HighA set-up,
under a team name the campaign does not know) must be placed after every corner, in
HighA's cluster, within one second of the kick.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from cornerfarm.common.bus import BusConfig, open_session
from cornerfarm.common.opponents.monitor import DISPINIT, MonitorEvents
from cornerfarm.common.opponents.rcglog import PlayModeChange
from cornerfarm.selector.data import read_db
from cornerfarm.worker.rcss.backend import RcssBackend
from cornerfarm.worker.rcss.ports import lease_ports
from tests import rcsskit

from .farmkit import free_port
from .test_rcglog import rcg_dir
from .test_selector import campaign_db

PARAMS, WHY = rcsskit.find_rcss()
LOGS = rcg_dir()
pytestmark = [
    pytest.mark.rcss,
    pytest.mark.skipif(PARAMS is None, reason=WHY),
    pytest.mark.skipif(LOGS is None, reason="real logs absent (../shared/rcg)"),
]
CORNERS = 3


def trainer_campaign_db(tmp: Path) -> tuple[Path, str]:
    """A campaign database whose clusters come from the real trainer logs (HighA's cluster
    plays F1, the others F2); returns it and HighA's cluster."""
    logs = sorted(LOGS.glob("F1__*.rcg.gz"))  # type: ignore[union-attr]
    db = campaign_db(tmp, logs, {"HighA": "F1", "ManA": "F2", "ZoneA": "F2"})
    return db, next(m.cluster for m in read_db(db).members if m.name == "HighA")


def watch_kicks(port: int, kicks: list[float], stop: threading.Event) -> None:
    """The test's own monitor: the time each corner kick is taken (play_on after a corner)."""
    parser = MonitorEvents()
    corner = False
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(0.2)
        server = None
        while not stop.is_set():
            try:
                if server is None:
                    sock.sendto(DISPINIT, ("127.0.0.1", port))
                data, server = sock.recvfrom(65536)
            except (TimeoutError, ConnectionRefusedError):
                continue
            now = time.monotonic()
            for event in parser.feed(data):
                if isinstance(event, PlayModeChange):
                    if corner and event.mode == "play_on":
                        kicks.append(now)
                    corner = event.mode.startswith("corner_kick")


def test_the_live_selector_places_the_opponent_after_every_corner(tmp_path: Path) -> None:
    db, high = trainer_campaign_db(tmp_path)
    with lease_ports(30000) as lease:  # a free triple, released for the game to take
        port = lease.triple.port
    _, theirs = rcsskit.formation_dirs()
    job = rcsskit.job(
        {**PARAMS, "port_base": port},  # type: ignore[dict-item]
        corners=CORNERS,
        opponent_spec={"name": "HighA", "team": "Stranger", "formation_dir": str(theirs)},
    )
    bus_port = free_port()
    router = open_session(BusConfig(mode="router", listen=(f"tcp/127.0.0.1:{bus_port}",)))
    published: list[dict] = []
    subscriber = router.declare_subscriber(
        "cornerfarm/select/live/*",
        lambda sample: published.append(
            {"key": str(sample.key_expr), **json.loads(sample.payload.to_bytes())}
        ),
    )
    live = subprocess.Popen(
        [sys.executable, "-m", "cornerfarm.cli.main", "select", "--db", str(db),
         "--live", f"127.0.0.1:{port}", "--us", "Attack", "--print", "json",
         "--connect", f"tcp/127.0.0.1:{bus_port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    printed: list[tuple[float, dict]] = []
    reader = threading.Thread(
        target=lambda: printed.extend(
            (time.monotonic(), json.loads(line))
            for line in live.stdout  # type: ignore[union-attr]
        ),
        daemon=True,
    )
    reader.start()
    kicks: list[float] = []
    stop = threading.Event()
    monitor = threading.Thread(target=watch_kicks, args=(port, kicks, stop), daemon=True)
    monitor.start()
    try:
        outcome = RcssBackend().play(job, tmp_path / "game")
    finally:
        stop.set()
        monitor.join(5)
        live.terminate()
        _, err = live.communicate(timeout=20)
        reader.join(5)
        subscriber.undeclare()
        router.close()
    assert outcome.n == CORNERS
    assert "watching 127.0.0.1" in err, err
    assert len(printed) == CORNERS, (printed, err)
    assert len(kicks) >= CORNERS, kicks
    print(
        "kick to printed placement, s:",
        [round(at - kicks[k], 3) for k, (at, _) in enumerate(printed)],
    )
    for k, (at, answer) in enumerate(printed):
        assert answer["team"] == "Stranger"
        assert answer["corners_seen"] == k + 1
        assert answer["placed_by"] == "nearest cluster by mean distance to members"
        assert answer["cluster"] == high and answer["formation"] == "F1"
        assert at - kicks[k] < 1.0, (at - kicks[k], k)
    assert [(b["key"], b["corners_seen"]) for b in published] == [
        ("cornerfarm/select/live/Stranger", k) for k in range(1, CORNERS + 1)
    ]
