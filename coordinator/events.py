"""What the coordinator's state thread is handed: one kind of event per bus callback.

The same names count refused messages (the store's rejections, by key), so an event and
the refusals it causes read alike in the progress and the database. Selector queries
are answered on their own thread (`selector_desk`); the state thread counts their
refusals at each batch.
"""

from __future__ import annotations

from enum import StrEnum


class Event(StrEnum):
    JOBS = "jobs"
    """A worker's JobRequest (a query: it is answered)."""
    RESULTS = "results"
    """A worker's Result (a query: answered with its Ack)."""
    RENEW = "renew"
    WORKER_UP = "worker-up"
    WORKER_DOWN = "worker-down"
    WORKER_STATE = "worker-state"
    TABLE = "table"
    PROGRESS = "progress"
    SELECT = "select"
    """The key Selector refusals are counted under (the desk's, taken each batch)."""
    WAKE = "wake"
    """Nothing to apply: the loop is woken to see that it should stop."""

    @property
    def is_query(self) -> bool:
        """A Zenoh query: a failure to handle it answers the asker with an error."""
        return self in _QUERIES

    @property
    def own_savepoints(self) -> bool:
        """Needs no savepoint around it: it writes only through `_accept` and
        `_undecodable`, which hold each result in a savepoint of its own, and `lease_jobs`
        in `_serve_waiting`, also in one of its own; or it writes nothing (a table or
        progress query, a wake-up)."""
        return self in (Event.JOBS, Event.RESULTS, Event.TABLE, Event.PROGRESS, Event.WAKE)


_QUERIES = frozenset({Event.JOBS, Event.RESULTS, Event.TABLE, Event.PROGRESS})
