"""Answering a Zenoh query: one reply or one error, and the query always dropped.

A querier may be gone by the time the answer leaves (its timeout, its worker's lease):
then the answer is logged and dropped, never raised into the state thread.
"""

from __future__ import annotations

import logging

import zenoh

log = logging.getLogger("cornerfarm.coordinator.node")


def payload_of(query: zenoh.Query) -> bytes:
    return b"" if query.payload is None else query.payload.to_bytes()


def reply(query: zenoh.Query, key: str, body: bytes | str, encoding: str) -> None:
    try:
        query.reply(key, body, encoding=encoding)
    except zenoh.ZError as exc:  # the querier is gone: its lease or retry covers it
        log.info("coordinator: reply on %s not delivered: %s", key, exc)
    finally:
        query.drop()


def reply_error(query: zenoh.Query, text: str) -> None:
    try:
        query.reply_err(text)
    except zenoh.ZError as exc:
        log.info("coordinator: error reply not delivered: %s", exc)
    finally:
        query.drop()
