"""Programs pinned: a result counts only if it was played with what the campaign pins.

The pure comparison and the campaign's `pins:` section; the engine's refusal (the item
and both values named, the job handed out again, not failed, and the worker told no
more); a real worker whose programs differ, which logs it and exits 7; a lease holder
on the bus whose pins differ, refused while an honest worker's results fold.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import msgspec
import pytest
import yaml

from cornerfarm.common import messages as m
from cornerfarm.common.bus import BusConfig, open_session
from cornerfarm.common.campaign import pins
from cornerfarm.common.campaign.backends import spec_of
from cornerfarm.common.campaign.loader import load_campaign
from cornerfarm.common.campaign.model import Backend
from cornerfarm.common.errors import ConfigError
from cornerfarm.common.keys import Keys
from cornerfarm.coordinator.store import JobState

from .farmkit import (
    INTERRUPTED,
    ask,
    db_value,
    free_port,
    ledger_matches_posteriors,
    logs,
    start_coordinator,
    start_worker,
    stop,
    wait_for,
    write_campaign,
)
from .test_engine import engine_for, play

SHA = "ab" * 32
REAL = "cornerfarm-synthetic 0.1.0"


def test_the_items_of_a_real_game_and_their_comparison() -> None:
    assert spec_of(Backend.RCSS).pin_items("F1", "ZoneA") == (
        "rcssserver",
        "programs/F1",
        "programs/ZoneA",
        "formation/F1",
        "formation/ZoneA",
    )
    pinned = {"rcssserver": ("rcssserver 19.0.0", "the campaign"), "programs/F1": (SHA, "w1")}
    got = {"rcssserver": "rcssserver 18.1.3", "programs/F1": SHA, "formation/F1": "cd" * 32}
    differences, new = pins.compare(pinned, got, spec_of(Backend.RCSS).pin_items("F1", "ZoneA"))
    assert [d.reason for d in differences] == [
        "rcssserver: the campaign pins 'rcssserver 19.0.0', this game was played with "
        "'rcssserver 18.1.3'"
    ]
    assert new == {"formation/F1": "cd" * 32}
    missing, _ = pins.compare(pinned, {}, ["programs/F1"])
    assert missing[0].reason == f"programs/F1: w1 pins {SHA!r}, this game does not say"
    assert pins.reported({"pins": {"programs/F1": "xyz"}}) == (
        "provenance pin 'programs/F1': expected a SHA-256 (64 hex digits, lower case), got 'xyz'"
    )
    assert pins.reported({"pins": [1]}) == "provenance 'pins' should be a map, got list"


@pytest.mark.parametrize(
    ("section", "expected"),
    [
        ({"programs/F1": SHA}, "not an item backend synthetic reports; items: synthetic"),
        ({"synthetic": 7}, "expected a non-empty text, got 7"),
        ({"synthetic": " "}, "expected a non-empty text"),
        ({"synthetic": "x" * 201}, "201 characters; a pin is at most 200"),
        ("all", "expected a mapping, got str"),
    ],
)
def test_a_bad_pin_is_named_with_its_line(tmp_path: Path, section: object, expected: str) -> None:
    path = write_campaign(tmp_path, 7447, extra={"pins": section})
    with pytest.raises(ConfigError, match=expected) as raised:
        load_campaign(path)
    assert "campaign.yaml:" in str(raised.value)


def test_a_real_campaigns_pins_are_checked_item_by_item(tmp_path: Path) -> None:
    """rcss items: known names only, hashes of 64 lower-case hex digits."""
    body = {
        "campaign": "r",
        "backend": {"name": "rcss", "params": {"player": "/bin/true", "coach": "/bin/true"}},
        "formations": [{"name": "F1", "formation_dir": "/nonexistent"}],
        "opponents": [{"name": "Z", "cluster": "c", "formation_dir": "/nonexistent"}],
        "pins": {
            "rcssserver": "rcssserver 19.0.0",
            "programs/F1": SHA.upper(),
            "formation/Z": "12",
            "programs/Nobody": SHA,
        },
    }
    path = tmp_path / "r.yaml"
    path.write_text(yaml.safe_dump(body))
    with pytest.raises(ConfigError) as raised:
        load_campaign(path)
    text = str(raised.value)
    assert "key 'pins.programs/F1': expected a SHA-256" in text
    assert "key 'pins.formation/Z': expected a SHA-256" in text
    assert "key 'pins.programs/Nobody': not an item backend rcss reports" in text
    assert "pins.rcssserver" not in text


def test_a_game_played_with_other_programs_is_refused_and_handed_out_again(
    tmp_path: Path,
) -> None:
    engine = engine_for(tmp_path, extra={"pins": {"synthetic": "cornerfarm-synthetic 9.9"}})
    with engine.store.transaction():
        engine.gate.pin_campaign(0.5)
        (job,) = engine.lease_jobs("w", 1, ["synthetic"], 1.0)
    result = msgspec.structs.replace(play(job), provenance={"pins": {"synthetic": REAL}})
    with engine.store.transaction():
        ack = engine.accept_result(result, 2.0)
    assert ack.status == m.AckStatus.WRONG_PROGRAMS
    assert ack.reason == (
        "synthetic: the campaign pins 'cornerfarm-synthetic 9.9', this game was played with "
        f"'{REAL}'"
    )
    row = engine.store.jobs.job(job.job_id)
    assert row is not None and row.state == JobState.QUEUED and row.failures == 0
    assert engine.store.ledger() == []
    assert "other programs than the campaign pins" in engine.gate.refusal("w")
    assert engine.gate.refusal("w2") == ""


def test_the_first_folded_result_pins_what_nothing_pins_yet(tmp_path: Path) -> None:
    engine = engine_for(tmp_path)
    with engine.store.transaction():
        first, second = engine.lease_jobs("w1", 2, ["synthetic"], 1.0)
    good = msgspec.structs.replace(play(first, "w1"), provenance={"pins": {"synthetic": REAL}})
    with engine.store.transaction():
        assert engine.accept_result(good, 2.0).status == m.AckStatus.FOLDED
    assert engine.store.pins.get() == {"synthetic": (REAL, f"worker w1 (job {first.job_id})")}
    other = msgspec.structs.replace(
        play(second, "w1"), provenance={"pins": {"synthetic": "cornerfarm-synthetic 0.0.9"}}
    )
    with engine.store.transaction():
        ack = engine.accept_result(other, 3.0)
    assert ack.status == m.AckStatus.WRONG_PROGRAMS
    assert f"worker w1 (job {first.job_id}) pins '{REAL}'" in ack.reason


def test_a_campaign_pin_replaces_a_learnt_one_and_says_so(tmp_path: Path, caplog) -> None:
    engine = engine_for(tmp_path)
    with engine.store.transaction():
        engine.store.pins.learn({"synthetic": "old"}, "w9", "j0000001", 1.0)
    engine.gate.campaign = dataclasses.replace(engine.campaign, pins={"synthetic": REAL})
    with caplog.at_level("WARNING"), engine.store.transaction():
        engine.gate.pin_campaign(2.0)
    assert "pin synthetic: the campaign pins" in caplog.text and "'old'" in caplog.text
    assert engine.store.pins.get() == {"synthetic": (REAL, "the campaign")}


def test_a_worker_whose_programs_differ_logs_it_and_exits_7(tmp_path: Path) -> None:
    """A real worker's first result is refused (the campaign pins another game model): it
    says why at WARNING, stops at once and exits 7; its game goes back to the queue,
    nothing is folded, and a second request of the same worker is refused too."""
    port = free_port()
    path = write_campaign(
        tmp_path, port, duration_s=0.2, extra={"pins": {"synthetic": "cornerfarm-synthetic 9.9"}}
    )
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(path, tmp_path)
    try:
        worker = start_worker(port, tmp_path, "w1", "--slots", "2")
        assert worker.wait(timeout=60) == 7, logs(tmp_path)
        log = (tmp_path / "w1.log").read_text()
        assert "WARNING" in log and "synthetic: the campaign pins 'cornerfarm-synthetic 9.9'" in log
        assert "stopping: its games are played with other programs" in log
        assert db_value(db, "SELECT COUNT(*) FROM ledger") == 0
        assert db_value(db, "SELECT MAX(failures) FROM jobs") == 0
        again = start_worker(port, tmp_path, "w1", "--slots", "1")
        assert again.wait(timeout=60) == 7, logs(tmp_path)
        assert "the coordinator hands it no more games" in (tmp_path / "w1.log").read_text()
    finally:
        assert stop(coordinator) == INTERRUPTED, logs(tmp_path)


def test_a_lease_holder_with_other_programs_is_refused_while_an_honest_worker_folds(
    tmp_path: Path,
) -> None:
    """Pinned by the first result (the honest worker's, which starts first); then a
    client leases games as `odd` and sends results reporting another game model: every
    one is refused, and the campaign still ends with the honest worker's games."""
    port = free_port()
    path = write_campaign(tmp_path, port, duration_s=0.3)
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(path, tmp_path)
    honest = start_worker(port, tmp_path, "w1", "--slots", "2", "--exit-when-done")
    keys = Keys()
    refused = 0
    try:
        wait_for(lambda: db_value(db, "SELECT COUNT(*) FROM pins") == 1, 30, "the first pin")
        bus = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
        with open_session(bus) as session:
            token = session.liveliness().declare_token(keys.worker_token("odd"))
            for _ in range(3):
                request = m.encode(m.JobRequest("odd", 1, ["synthetic"], hold=True))
                (body,) = ask(session, keys.jobs("odd"), request)
                assert body is not None
                batch = m.decode(body, m.JobBatch)
                if batch.refusal:
                    assert "other programs than the campaign pins" in batch.refusal
                    break
                for entry in batch.jobs:
                    job = m.job_from_dict(entry)
                    lie = msgspec.structs.replace(
                        play(job, "odd"), provenance={"pins": {"synthetic": "patched 1.0"}}
                    )
                    (reply,) = ask(session, keys.results("odd"), m.encode(lie))
                    ack = m.decode(reply, m.Ack)
                    assert ack.status == m.AckStatus.WRONG_PROGRAMS, ack
                    assert "'patched 1.0'" in ack.reason and f"'{REAL}'" in ack.reason
                    refused += 1
            token.undeclare()
        assert refused == 1  # then it is told it gets no more
        assert coordinator.wait(timeout=120) == 0, logs(tmp_path)
        assert honest.wait(timeout=60) == 0, logs(tmp_path)
        assert db_value(db, "SELECT COUNT(*) FROM ledger WHERE worker = 'odd'") == 0
        assert db_value(db, "SELECT COUNT(*) FROM ledger") > 0
        assert ledger_matches_posteriors(db)
        shown = subprocess.run(
            [sys.executable, "-m", "cornerfarm.cli.main", "table", "--db", str(db), "--format",
             "json"],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        table = json.loads(shown.stdout)
        assert table["pins"]["synthetic"]["value"] == REAL
        assert table["pins"]["synthetic"]["from"].startswith("worker w1 (job ")
    finally:
        stop(honest)
        stop(coordinator)
