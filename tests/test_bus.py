"""The thin Zenoh layer: settings become a config; mistakes are named, not retried."""

from __future__ import annotations

import threading
import time

import pytest

from cornerfarm.common.bus import BusConfig, ask_until_answered, open_session, zenoh_config
from cornerfarm.common.errors import BusError, ConfigError

from .farmkit import free_port


def test_a_bad_zenoh_key_is_a_config_error_naming_it() -> None:
    with pytest.raises(ConfigError, match="bogus/key"):
        zenoh_config(BusConfig(overrides={"bogus/key": 1}))


def test_a_missing_zenoh_config_file_is_named(tmp_path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.json5"):
        zenoh_config(BusConfig(config_file=tmp_path / "nope.json5"))


def test_no_router_is_a_bus_error_saying_where() -> None:
    port = free_port()
    with pytest.raises(BusError, match=f"cannot connect to tcp/127.0.0.1:{port}"):
        open_session(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",)))


def test_router_and_client_talk_on_loopback() -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with open_session(BusConfig(mode="router", listen=(endpoint,))) as router:
        router.declare_queryable("t/echo", lambda q: (q.reply("t/echo", b"pong"), q.drop()))
        with open_session(BusConfig(mode="client", connect=(endpoint,))) as client:
            replies = list(client.get("t/echo", timeout=5))
            assert [r.ok.payload.to_bytes() for r in replies] == [b"pong"]


def test_asking_again_finds_a_queryable_declared_after_the_router_came_up() -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with (
        open_session(BusConfig(mode="router", listen=(endpoint,))) as router,
        open_session(BusConfig(mode="client", connect=(endpoint,))) as client,
    ):
        assert list(client.get("t/late", timeout=5)) == []  # nobody answers yet
        declared: list = []

        def declare_later() -> None:
            time.sleep(0.5)
            declared.append(
                router.declare_queryable("t/late", lambda q: (q.reply("t/late", b"here"), q.drop()))
            )

        threading.Thread(target=declare_later).start()
        samples = ask_until_answered(client, "t/late", timeout=10)
        assert [s.payload.to_bytes() for s in samples] == [b"here"]


def test_asking_again_gives_up_when_its_time_is_out() -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with open_session(BusConfig(mode="router", listen=(endpoint,))) as router:
        started = time.monotonic()
        assert ask_until_answered(router, "t/nobody", timeout=1.0) == []
        assert 0.8 <= time.monotonic() - started < 5
