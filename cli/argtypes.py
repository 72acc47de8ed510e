"""Argument types of the command line: a bad value is a usage error (exit code 2), named.

Each is an argparse `type=`: argparse prints `cornerfarm CMD: error: argument --X: ...`
with the command's usage and exits with 2, before any work starts.
"""

from __future__ import annotations

import argparse
import math

from cornerfarm.common import messages
from cornerfarm.common.errors import DecodeError


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def open_fraction(text: str) -> float:
    """A number strictly between 0 and 1 (an error probability, a mass)."""
    value = _number(text)
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"expected a number strictly between 0 and 1, got {text}")
    return value


def non_negative(text: str) -> float:
    """A finite number >= 0 (a distance)."""
    value = _number(text)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return value


def slots(text: str) -> str:
    """'auto' or an integer >= 1 (kept as text: 'auto' is resolved once the campaign is known)."""
    if text != "auto":
        try:
            positive_int(text)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(
                f"expected a positive integer or 'auto', got {text!r}"
            ) from None
    return text


def key_value(text: str) -> str:
    """KEY:VALUE with a non-empty KEY."""
    key, sep, _ = text.partition(":")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY:VALUE, got {text!r}")
    return text


def endpoint(text: str) -> str:
    """A Zenoh endpoint with its protocol, e.g. tcp/10.0.0.5:7447."""
    from cornerfarm.common.bus import endpoint_problem

    if (problem := endpoint_problem(text)) is not None:
        raise argparse.ArgumentTypeError(problem)
    return text


def worker_id(text: str) -> str:
    """A name the bus can carry: a key chunk and a field of every message ('' stands for
    the default, HOSTNAME-PID)."""
    if text == "":
        return text
    try:
        messages.check(messages.JobRequest(text, 0, []))
    except DecodeError:
        raise argparse.ArgumentTypeError(
            f"{text!r} cannot be a worker id: 1 to {messages.MAX_NAME} characters, "
            "no '/', wildcard or whitespace"
        ) from None
    return text


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value
