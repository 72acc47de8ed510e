"""The thin Zenoh layer: settings become a config; mistakes are named, not retried."""

from __future__ import annotations

import pytest

from cornerfarm.common.bus import BusConfig, open_session, zenoh_config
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
