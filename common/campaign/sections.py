"""The settings sections of a campaign file (decision, games, backend, bus, per_team,
odd_workers), each read into its frozen settings with every problem named; `loader`
reads the rest."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cornerfarm.common import messages as wire
from cornerfarm.common.campaign.model import (
    BACKENDS,
    BUS_KEYS,
    BUS_MODES,
    DECISION_KEYS,
    DEFAULT_CORNER_KICKS,
    DEFAULT_ENDPOINT,
    DEFAULT_JOB_LEASE_S,
    DEFAULT_ODD_ALPHA,
    DEFAULT_ODD_WORKERS,
    DEFAULT_PER_TEAM_MIN_GAMES,
    DEFAULT_PREFIX,
    DEFAULT_RETRY_LIMIT,
    DEFAULT_SUCCESS,
    GAMES_KEYS,
    SEED_POLICIES,
    Backend,
    BusMode,
    BusSettings,
    GamesSettings,
    OddWorkerSettings,
    SeedPolicy,
)
from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.policy import DecisionPolicy
from cornerfarm.common.yamlsource import KeyPath, ProblemReader


class SectionReader(ProblemReader):
    """Typed reads that record a problem instead of raising, and the settings sections."""

    def mapping(self, data: Any, key: KeyPath) -> dict[str, Any]:
        if data is None:
            return {}
        if not isinstance(data, dict):
            self.problem(key, f"expected a mapping, got {type(data).__name__}")
            return {}
        return data

    def typed(
        self,
        data: dict[str, Any],
        name: str,
        kind: type | tuple[type, ...],
        default: Any,
        key: KeyPath,
    ) -> Any:
        if name not in data:
            return default
        value = data[name]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        ok = isinstance(value, kinds) and not (isinstance(value, bool) and bool not in kinds)
        if not ok:
            names = " or ".join(k.__name__ for k in kinds)
            self.problem((*key, name), f"expected {names}, got {value!r}")
            return default
        return value

    def fits_the_wire(self, name: str, key: KeyPath) -> None:
        """A name travels in every job: at most MAX_NAME characters."""
        if len(name) > wire.MAX_NAME:
            self.problem(key, f"{len(name)} characters; a name has at most {wire.MAX_NAME}")

    def few_enough_keys(self, entry: dict[str, Any], key: KeyPath) -> None:
        """Settings travel in every job: at most MAX_SPEC_KEYS keys."""
        if len(entry) > wire.MAX_SPEC_KEYS:
            self.problem(key, f"{len(entry)} keys; settings have at most {wire.MAX_SPEC_KEYS}")

    def outcome_names(
        self, entry: dict[str, Any], key: KeyPath, default: tuple[str, ...]
    ) -> list[str]:
        """`entry`'s `success`: a name or a list of outcome names, each fit for the wire."""
        success = entry.get("success", list(default))
        if isinstance(success, str):
            success = [success]
        if (
            not isinstance(success, list)
            or not success
            or not all(isinstance(s, str) for s in success)
        ):
            self.problem((*key, "success"), f"expected a list of outcome names, got {success!r}")
            return list(default)
        for i, outcome in enumerate(success):
            self.fits_the_wire(outcome, (*key, "success", i))
        return success

    def decision(self, data: Any) -> DecisionPolicy | None:
        key: KeyPath = ("decision",)
        entry = self.mapping(data, key)
        self.unknown_keys(entry, DECISION_KEYS, key)
        values = {k: v for k, v in entry.items() if k in DECISION_KEYS}
        for pair in ("prior", "rope"):
            if pair in values:
                value = values[pair]
                if (
                    not isinstance(value, list)
                    or len(value) != 2
                    or not all(
                        isinstance(v, int | float) and not isinstance(v, bool) for v in value
                    )
                ):
                    self.problem((*key, pair), f"expected two numbers [x, y], got {value!r}")
                    return None
                try:
                    values[pair] = (float(value[0]), float(value[1]))
                except OverflowError:
                    self.problem((*key, pair), "a number too large for a float")
                    return None
        # Each setting alone first (with the rule it is read under), so that every bad one
        # is named in one run; then all together, for the problems of a combination.
        # A bad rule is named once, not on every setting read under it.
        rule: dict[str, Any] = {}
        found = False
        if "rule" in values:
            try:
                DecisionPolicy(rule=values["rule"])
                rule = {"rule": values["rule"]}
            except InvalidInputError as exc:
                self.problem((*key, "rule"), str(exc))
                found = True
        for name, value in values.items():
            if name == "rule":
                continue
            try:
                DecisionPolicy(**{**rule, name: value})
            except (InvalidInputError, TypeError) as exc:
                self.problem((*key, name), str(exc))
                found = True
        if found:
            return None
        try:
            return DecisionPolicy(**values)
        except InvalidInputError as exc:
            field_name = str(exc).split(" ", 1)[0]
            self.problem((*key, field_name), str(exc))
        except TypeError as exc:
            self.problem(key, f"bad decision settings: {exc}")
        return None

    def games(self, data: Any) -> GamesSettings:
        key: KeyPath = ("games",)
        entry = self.mapping(data, key)
        self.unknown_keys(entry, GAMES_KEYS, key)
        corners = self.typed(entry, "corner_kicks", int, DEFAULT_CORNER_KICKS, key)
        if not 1 <= corners <= wire.MAX_CORNER_KICKS:
            self.problem(
                (*key, "corner_kicks"), f"must be 1 to {wire.MAX_CORNER_KICKS}, got {corners}"
            )
        success = self.outcome_names(entry, key, DEFAULT_SUCCESS)
        policy = self.typed(entry, "seed_policy", str, "per-job", key)
        if policy not in SEED_POLICIES:
            self.problem(
                (*key, "seed_policy"), f"expected one of {', '.join(SEED_POLICIES)}, got {policy!r}"
            )
        retry = self.typed(entry, "retry_limit", int, DEFAULT_RETRY_LIMIT, key)
        if not 1 <= retry <= wire.MAX_ATTEMPT:
            self.problem((*key, "retry_limit"), f"must be 1 to {wire.MAX_ATTEMPT}, got {retry}")
        seed_policy = SeedPolicy(policy) if policy in SEED_POLICIES else SeedPolicy.PER_JOB
        return GamesSettings(corners, tuple(success), seed_policy, retry)

    def backend(self, data: Any) -> tuple[Backend | None, dict[str, Any]]:
        """The backend's name (None, with a problem, for an unknown one) and params."""
        key: KeyPath = ("backend",)
        if isinstance(data, str):
            data = {"name": data}
        entry = self.mapping(data, key)
        self.unknown_keys(entry, {"name", "params"}, key)
        name = self.typed(entry, "name", str, Backend.SYNTHETIC, key)
        if name not in BACKENDS:
            self.problem((*key, "name"), f"expected one of {', '.join(BACKENDS)}, got {name!r}")
        params = self.mapping(entry.get("params"), (*key, "params"))
        self.few_enough_keys(params, (*key, "params"))
        return (Backend(name) if name in BACKENDS else None), dict(params)

    def bus(self, data: Any) -> BusSettings:
        key: KeyPath = ("bus",)
        entry = self.mapping(data, key)
        self.unknown_keys(entry, BUS_KEYS, key)
        name = self.typed(entry, "mode", str, BusMode.ROUTER, key)
        if name not in BUS_MODES:
            self.problem((*key, "mode"), f"expected one of {', '.join(BUS_MODES)}, got {name!r}")
        mode = BusMode(name) if name in BUS_MODES else BusMode.ROUTER
        listen = self.endpoints(
            entry, "listen", [DEFAULT_ENDPOINT] if mode == BusMode.ROUTER else []
        )
        connect = self.endpoints(entry, "connect", [])
        if mode == BusMode.CLIENT and not connect:
            self.problem((*key, "connect"), "mode client needs at least one router endpoint")
        lease_ms = self.typed(entry, "lease_ms", int, None, key)
        job_lease = float(self.typed(entry, "job_lease_s", (int, float), DEFAULT_JOB_LEASE_S, key))
        if not 0 < job_lease <= wire.MAX_LEASE_S:
            self.problem(
                (*key, "job_lease_s"), f"must be above 0 and at most a week, got {job_lease}"
            )
        prefix = self.typed(entry, "prefix", str, DEFAULT_PREFIX, key)
        if not prefix or any(c in prefix for c in "*$#?") or prefix.startswith("/"):
            self.problem(
                (*key, "prefix"), f"expected a plain key such as 'cornerfarm', got {prefix!r}"
            )
        zconf = self.typed(entry, "zenoh_config", str, None, key)
        zconf_path = None
        if zconf is not None:
            zconf_path = Path(zconf)
            if not zconf_path.is_absolute():
                zconf_path = self.source.parent / zconf_path
            if not zconf_path.exists():
                self.problem((*key, "zenoh_config"), f"no such file: {zconf_path}")
        raw = self.mapping(entry.get("zenoh"), (*key, "zenoh"))
        return BusSettings(
            mode, tuple(listen), tuple(connect), lease_ms, job_lease, prefix, zconf_path, dict(raw)
        )

    def endpoints(self, entry: dict[str, Any], name: str, default: list[str]) -> list[str]:
        value = entry.get(name, default)
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            self.problem(
                ("bus", name), f"expected a list of endpoints like 'tcp/HOST:PORT', got {value!r}"
            )
            return default
        for i, endpoint in enumerate(value):
            problem = endpoint_problem(endpoint)
            if problem is not None:
                self.problem(("bus", name, i), problem)
        return value

    def odd_workers(self, data: Any) -> OddWorkerSettings:
        key: KeyPath = ("odd_workers",)
        entry = self.mapping(data, key)
        self.unknown_keys(entry, {"alpha", "workers"}, key)
        alpha = self.typed(entry, "alpha", (int, float), DEFAULT_ODD_ALPHA, key)
        if not 0.0 < alpha < 1.0:
            self.problem((*key, "alpha"), f"must be strictly between 0 and 1, got {alpha!r}")
        workers = self.typed(entry, "workers", int, DEFAULT_ODD_WORKERS, key)
        if not 1 <= workers <= wire.MAX_SLOTS:
            self.problem((*key, "workers"), f"must be 1 to {wire.MAX_SLOTS}, got {workers!r}")
        return OddWorkerSettings(alpha=alpha, workers=workers)

    def per_team(self, data: Any) -> tuple[bool, int]:
        key: KeyPath = ("per_team",)
        if data is None or data is False:
            return False, 0
        if data is True:
            return True, DEFAULT_PER_TEAM_MIN_GAMES
        entry = self.mapping(data, key)
        self.unknown_keys(entry, {"min_games"}, key)
        games = self.typed(entry, "min_games", int, DEFAULT_PER_TEAM_MIN_GAMES, key)
        if games < 1:
            self.problem((*key, "min_games"), f"must be at least 1, got {games}")
        return True, games


def endpoint_problem(endpoint: str) -> str | None:
    """Why `endpoint` is no Zenoh endpoint `PROTOCOL/HOST:PORT`, or None (the port of an
    IP endpoint must be 0 to 65535: Zenoh would blame another process on it). The one
    rule of the campaign file, the command line and the bus."""
    if "/" not in endpoint:
        return (
            f"endpoint {endpoint!r} needs its protocol: e.g. tcp/{endpoint} (or tls/...); "
            "expected an endpoint like 'tcp/HOST:PORT'"
        )
    protocol, _, address = endpoint.partition("/")
    if protocol in ("tcp", "udp", "tls", "quic", "ws"):
        port = address.split("#", 1)[0].rpartition(":")[2]
        if not port.isdigit() or not 0 <= int(port) <= 65535:
            return f"endpoint {endpoint!r}: the port must be a number from 0 to 65535, got {port!r}"
    return None
