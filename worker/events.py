"""What the worker's one event queue carries: the kind of each event and its payload.

Every thread (Zenoh's callbacks, the slot watchers, a signal handler) only puts an event
on the queue; the worker's loop is the one that acts on it.
"""

from __future__ import annotations

from enum import StrEnum


class WorkerEvent(StrEnum):
    SLOT = "slot"
    """A game slot's answer (its result, its death, or its process gone): SlotAnswer."""
    REPLY = "reply"
    """A reply to an exchange with the coordinator: (token, body or None for an error)."""
    DONE = "done"
    """An exchange's query has ended, with or without a reply: its token."""
    WAKE = "wake"
    """A signal asks the loop to look again: None."""
    STOP = "stop"
    """A StopGames sample: its body, or its size when it is too large to read."""
