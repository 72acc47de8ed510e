"""The Selector desk on a real Zenoh router, closing: it waits for its answers no longer
than its timeout, the queries still queued and any that come later are told the
coordinator is stopping, one refused after it closed is still answered, and every query
gets exactly one reply."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from cornerfarm.common import messages as m
from cornerfarm.common.bus import BusConfig, open_session
from cornerfarm.common.errors import SelectionError
from cornerfarm.coordinator.replies import reply_error
from cornerfarm.coordinator.selector_desk import MAX_WAITING, STOPPING, SelectorDesk

from .farmkit import free_port

KEY = "cornerfarm-test/select"


@pytest.fixture
def sessions() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router_bus = BusConfig(mode="router", listen=(endpoint,))
    with (
        open_session(router_bus) as router,
        open_session(BusConfig(mode="client", connect=(endpoint,))) as client,
    ):
        yield router, client


def ask(client: zenoh.Session, team: str) -> list[zenoh.Reply]:
    """Every reply to one query."""
    return list(client.get(KEY, payload=json.dumps({"team": team}).encode(), timeout=15))


def text(reply: zenoh.Reply) -> tuple[str, str]:
    if reply.ok is not None:
        return "ok", json.loads(reply.ok.payload.to_bytes())["team"]
    assert reply.err is not None
    return "error", reply.err.payload.to_string()


def test_a_closing_desk_answers_what_it_holds_then_says_it_is_stopping(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    router, client = sessions
    answering = threading.Event()
    release = threading.Event()

    def selector(asked: m.SelectQuery) -> dict[str, Any]:
        """Holds the first query it answers until the test releases it, then cannot
        place its team: a refusal that comes after the desk has closed."""
        answering.set()
        release.wait(15)
        raise SelectionError(f"team {asked.team!r} cannot be placed")

    stopped = threading.Event()

    def answer_refusals() -> None:
        """The state thread's part (it counts, then answers), until its loop has ended."""
        if not stopped.is_set():
            for refusal in desk.take_refusals():
                reply_error(refusal.query, refusal.answer)

    desk = SelectorDesk(selector, KEY, wake=answer_refusals)
    queryable = router.declare_queryable(KEY, desk.submit)
    got: dict[str, list[zenoh.Reply]] = {}

    def asker(team: str) -> threading.Thread:
        thread = threading.Thread(target=lambda: got.__setitem__(team, ask(client, team)))
        thread.start()
        return thread

    try:
        deadline = time.monotonic() + 10  # a fresh client may not see the queryable yet
        while not answering.is_set() and time.monotonic() < deadline:
            first = asker("t0")
            answering.wait(0.5)
        assert answering.is_set(), "the desk was never reached"
        first.join(0.1)
        assert first.is_alive()  # t0 is being answered, held by the selector
        teams = [f"t{i}" for i in range(1, MAX_WAITING + 3)]  # two more than the queue holds
        askers = []
        for team in teams:
            askers.append(asker(team))
            time.sleep(0.005)  # queued in this order
        time.sleep(0.2)
        started = time.monotonic()
        desk.close(timeout=0.5)  # the queue is full and its one query is held
        closing_s = time.monotonic() - started
        answer_refusals()  # as the coordinator does once more after closing the desk
        stopped.set()
        release.set()
        for thread in [first, *askers]:
            thread.join(15)
        late = ask(client, "late")
        desk.thread.join(2)
    finally:
        release.set()
        queryable.undeclare()

    assert 0.45 < closing_s < 0.6, closing_s  # its timeout, once, though nothing moved
    assert not desk.thread.is_alive()  # it ended after the query it was answering
    # refused after the state thread's last look: answered by the desk, not lost
    assert [text(r) for r in got["t0"]] == [("error", "SelectionError: team 't0' cannot be placed")]
    assert all(len(got[t]) == 1 for t in teams), {t: len(got[t]) for t in teams}
    refused = [text(got[t][0]) for t in teams]
    assert refused[:MAX_WAITING] == [("error", STOPPING)] * MAX_WAITING, refused
    assert all(kind == "error" and r.startswith("busy") for kind, r in refused[MAX_WAITING:])
    assert [text(r) for r in late] == [("error", STOPPING)]
