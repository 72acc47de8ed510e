"""The range checks the statistics share, each with its one message.

Pure and scipy-free (the policy imports it): a value out of range raises
InvalidInputError naming the setting, the range and the value given.
"""

from __future__ import annotations

import numbers
from typing import TYPE_CHECKING

from cornerfarm.common.errors import InvalidInputError

if TYPE_CHECKING:
    from numpy.typing import NDArray


def check_open_unit(name: str, value: object) -> None:
    """`value` is a number strictly between 0 and 1 (a mass, an error probability)."""
    if isinstance(value, bool) or not (isinstance(value, numbers.Real) and 0.0 < value < 1.0):
        raise InvalidInputError(f"{name} must be strictly between 0 and 1, got {value!r}")


def check_at_least_one(name: str, value: object) -> None:
    """`value` is a whole number >= 1 (a count of games)."""
    if isinstance(value, bool) or not (isinstance(value, numbers.Integral) and value >= 1):
        raise InvalidInputError(f"{name} must be at least 1, got {value!r}")


def check_game_pairs(na: NDArray, ka: NDArray, nb: NDArray, kb: NDArray, least: int) -> None:
    """Every game of both formations has n >= `least` corner kicks and 0 <= k <= n."""
    if any((n < least).any() or (k < 0).any() or (k > n).any() for n, k in ((na, ka), (nb, kb))):
        raise InvalidInputError(f"a game's counts must satisfy n >= {least} and 0 <= k <= n")
