"""The worker's prefetch: none next to real-length games, a window next to short ones."""

from __future__ import annotations

from cornerfarm.worker.pace import MAX_PREFETCH_PER_SLOT, WINDOW_TRIPS, Pace


def test_nothing_is_prefetched_before_games_and_round_trips_are_known() -> None:
    pace = Pace()
    assert pace.prefetch() == 0
    pace.game(0.001)
    assert pace.prefetch() == 0
    pace.round_trip(0.002)
    assert pace.prefetch() > 0


def test_real_length_games_lease_only_what_is_played() -> None:
    pace = Pace()
    for _ in range(5):
        pace.game(90.0)  # a corner-kick-only game of rcssserver
        pace.round_trip(0.003)
    assert pace.prefetch() == 0
    one_second = Pace()
    one_second.game(1.0)
    one_second.round_trip(0.002)
    assert one_second.prefetch() == 0


def test_short_games_cover_a_window_of_round_trips_up_to_the_cap() -> None:
    pace = Pace()
    pace.game(0.004)
    pace.round_trip(0.002)
    assert pace.prefetch() == int(WINDOW_TRIPS * 0.002 / 0.004)
    instant = Pace()
    instant.game(0.0)
    instant.round_trip(0.002)
    assert instant.prefetch() == MAX_PREFETCH_PER_SLOT


def test_a_held_request_is_not_taken_for_the_link_delay() -> None:
    """A long-polled request lasts up to a second; the window uses the fastest trip."""
    pace = Pace()
    pace.game(0.1)
    pace.round_trip(0.002)
    pace.round_trip(1.0)
    assert pace.prefetch() == 0


def test_game_time_follows_a_change_of_game_length() -> None:
    pace = Pace()
    pace.game(0.0005)
    pace.round_trip(0.002)
    assert pace.prefetch() == MAX_PREFETCH_PER_SLOT
    for _ in range(40):
        pace.game(2.0)
    assert pace.prefetch() == 0
