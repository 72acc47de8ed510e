"""Roles on the bus: a roster (user -> role) and the Zenoh access control it grants.

Four roles, each allowed exactly the key expressions and message kinds it needs, every
other message denied by the coordinator's router before it reaches anyone:

- coordinator: everything under the farm's prefix (when it is a client of another
  router; as the router itself its own session is not filtered);
- worker: ask for jobs and deliver results under its own id (`jobs/ID`, `results/ID`),
  renew its leases (`renew/ID`), publish its own state (`progress/worker-state/ID`) and
  liveliness token (`workers/ID`), hear `stop`; a worker user tied to a `host` may use
  only the ids HOST and HOST-anything (the default id is HOSTNAME-PID), so that one host
  can be shut out alone and cannot speak for another;
- monitor: read the progress topics and the table (subscribe and query): it cannot
  publish, request jobs, send results or renew leases;
- selector: query the Selector (`select`) and publish what `select --live` places
  (`select/live/**`), nothing else.

Pure: reads the roster file and builds the settings; `cornerfarm acl` writes them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

from cornerfarm.common.errors import ConfigError
from cornerfarm.common.keys import Keys
from cornerfarm.common.yamlsource import KeyPath, ProblemReader, load_with_lines

DEFAULT_PREFIX = "cornerfarm"
USER = re.compile(r"^[A-Za-z0-9._@+-]{1,64}$")
"""A bus user name: what Zenoh's user/password dictionary takes (no ':' or spaces)."""
HOST = re.compile(r"^[A-Za-z0-9._-]{1,63}$")
"""A host name, which worker ids start with (HOSTNAME-PID by default)."""
MAX_PASSWORD = 256


class Role(StrEnum):
    COORDINATOR = "coordinator"
    WORKER = "worker"
    MONITOR = "monitor"
    SELECTOR = "selector"


@dataclass(frozen=True)
class Member:
    user: str
    role: Role
    host: str | None = None
    """A worker user tied to one host: its workers' ids are HOST or HOST-anything."""
    password: str | None = None
    """Given in the roster; else kept from the users file, or generated."""

    @property
    def worker_ids(self) -> tuple[str, ...]:
        """Key chunks its workers may use: any, or its host's ids."""
        return ("*",) if self.host is None else (self.host, f"{self.host}-$*")


@dataclass(frozen=True)
class Roster:
    prefix: str
    members: tuple[Member, ...]

    def of_role(self, role: Role) -> list[Member]:
        return [m for m in self.members if m.role == role]


MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
"""Zenoh 1.x's access-control message kinds."""


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": key_exprs,
    }


def role_rules(role: Role, keys: Keys, ids: tuple[str, ...] = ("*",)) -> list[dict[str, Any]]:
    """What one role may send (ingress, into the router) and receive (egress): the rules
    of one subject, with ids `ids` for a worker."""
    p = keys.prefix
    if role == Role.COORDINATOR:
        return [
            _rule("coordinator-in", "ingress", list(MESSAGES), [f"{p}/**"]),
            _rule("coordinator-out", "egress", list(MESSAGES), [f"{p}/**"]),
        ]
    if role == Role.WORKER:
        asks = [f"{p}/{kind}/{i}" for kind in ("jobs", "results") for i in ids]
        return [
            _rule("worker-ask", "ingress", ["query"], asks),
            _rule("worker-answers", "egress", ["reply"], asks),
            _rule(
                "worker-say",
                "ingress",
                ["put"],
                [f"{p}/renew/{i}" for i in ids] + [keys.worker_state(i) for i in ids],
            ),
            _rule(
                "worker-alive", "ingress", ["liveliness_token"], [keys.worker_token(i) for i in ids]
            ),
            _rule("worker-hear", "ingress", ["declare_subscriber"], [keys.stop]),
            _rule("worker-stops", "egress", ["put"], [keys.stop]),
        ]
    if role == Role.MONITOR:
        watched = [keys.progress_all, f"{keys.select}/live/**"]
        asked = [keys.progress_all, keys.table]
        return [
            _rule("monitor-subscribe", "ingress", ["declare_subscriber"], watched),
            _rule("monitor-samples", "egress", ["put"], watched),
            _rule("monitor-ask", "ingress", ["query"], asked),
            _rule("monitor-answers", "egress", ["reply"], asked),
        ]
    return [
        _rule("selector-ask", "ingress", ["query"], [keys.select]),
        _rule("selector-answers", "egress", ["reply"], [keys.select]),
        _rule("selector-live", "ingress", ["put"], [f"{keys.select}/live/**"]),
    ]


def access_control(roster: Roster) -> dict[str, Any]:
    """The `access_control` block of the coordinator's Zenoh configuration: everything
    denied but what each member's role is allowed."""
    keys = Keys(roster.prefix)
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    groups: dict[tuple[Role, str | None], list[str]] = {}
    for member in roster.members:
        groups.setdefault((member.role, member.host), []).append(member.user)
    for (role, host), users in groups.items():
        group = f"{role}" if host is None else f"{role}@{host}"
        own = [
            {**rule, "id": f"{group}:{rule['id']}"}
            for rule in role_rules(
                role, keys, ("*",) if host is None else Member("", role, host).worker_ids
            )
        ]
        rules += own
        subjects.append({"id": group, "usernames": sorted(users)})
        policies.append({"id": group, "rules": [r["id"] for r in own], "subjects": [group]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def load_roster(path: Path) -> Roster:
    """The roster file; ConfigError lists every problem, each with its line."""
    data, lines = load_with_lines(path, defer_twice=True)
    reader = _Reader(path, lines)
    roster = reader.roster(data)
    if reader.problems:
        raise ConfigError(reader.problems)
    return roster


class _Reader(ProblemReader):
    def roster(self, data: Any) -> Roster:
        if not isinstance(data, dict):
            self.problem((), "expected a mapping with `users:` (user -> role)")
            return Roster(DEFAULT_PREFIX, ())
        self.unknown_keys(data, {"prefix", "users"}, ())
        prefix = data.get("prefix", DEFAULT_PREFIX)
        if not isinstance(prefix, str) or not re.fullmatch(
            r"[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*", prefix
        ):
            self.problem(("prefix",), f"expected key chunks such as 'cornerfarm', got {prefix!r}")
            prefix = DEFAULT_PREFIX
        users = data.get("users")
        if not isinstance(users, dict) or not users:
            self.problem(("users",), "expected a mapping of users, each to its role or "
                         "{role: ..., host: ..., password: ...}")  # fmt: skip
            return Roster(prefix, ())
        members = [m for name, entry in users.items() if (m := self.member(name, entry))]
        self.hosts_apart(members)
        return Roster(prefix, tuple(members))

    def member(self, name: Any, entry: Any) -> Member | None:
        key: KeyPath = ("users", name)
        if not isinstance(name, str) or not USER.match(name):
            self.problem(key, f"a user name is 1 to 64 letters, digits or . _ @ + -, got {name!r}")
            return None
        body = {"role": entry} if isinstance(entry, str) else entry
        if not isinstance(body, dict):
            self.problem(key, f"expected a role or {{role: ...}}, got {entry!r}")
            return None
        self.unknown_keys(body, {"role", "host", "password"}, key)
        roles = ", ".join(Role)
        try:
            role = Role(body.get("role"))
        except ValueError:
            self.problem(
                (*key, "role"), f"role {body.get('role')!r} does not exist; roles: {roles}"
            )
            return None
        host = body.get("host")
        if host is True:
            host = name
        if host is not None and (
            role != Role.WORKER or not isinstance(host, str) or not HOST.match(host)
        ):
            why = (
                "only a worker user has a host"
                if role != Role.WORKER
                else "expected a host name or true"
            )
            self.problem((*key, "host"), f"{why}, got {host!r}")
            return None
        password = body.get("password")
        if password is not None and (
            not isinstance(password, str)
            or not password
            or len(password) > MAX_PASSWORD
            or any(c in password for c in "\r\n")
        ):
            self.problem((*key, "password"), f"expected one line of 1 to {MAX_PASSWORD} characters")
            return None
        return Member(name, role, host, password)

    def hosts_apart(self, members: list[Member]) -> None:
        """Two hosts whose ids overlap (pc01's HOST-anything covers pc01-2's ids)."""
        hosts = sorted({m.host for m in members if m.host is not None})
        for a in hosts:
            for b in hosts:
                if a != b and b.startswith(f"{a}-"):
                    self.problem(("users",), f"hosts {a!r} and {b!r} overlap: the ids of {a} "
                                 f"({a}-anything) include those of {b}; rename one")  # fmt: skip
