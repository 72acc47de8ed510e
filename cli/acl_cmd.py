"""`cornerfarm acl`: the coordinator's access control and users file from a roster."""

from __future__ import annotations

import argparse
import json
import os
import secrets
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from cornerfarm.cli import exitcodes
from cornerfarm.common.errors import ConfigError, UsageError

PASSWORD_BYTES = 24
"""A generated password: 24 random bytes, 32 URL-safe characters."""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "acl",
        help="write the bus's access control and users file from a roster (role per user)",
        description="From a roster (YAML: users, each with a role: coordinator, worker, "
        "monitor or selector; a worker user may be tied to one host), write the "
        "coordinator's Zenoh configuration with an access_control block that allows each "
        "role exactly what it needs, and the user/password file it reads. Passwords "
        "already in the users file are kept; new users get generated ones.",
    )
    p.add_argument("roster", type=Path, help="roster YAML file")
    p.add_argument(
        "--config",
        type=Path,
        required=True,
        help="the coordinator's Zenoh configuration to write (JSON5; name it in the "
        "campaign's bus.zenoh_config or give it to `coordinator --zenoh-config`)",
    )
    p.add_argument(
        "--users", type=Path, required=True, help="the user:password file to write (mode 600)"
    )
    p.add_argument(
        "--users-path",
        default=None,
        help="where the coordinator will read the users file (default: --users, absolute)",
    )
    p.add_argument(
        "--clients",
        type=Path,
        default=None,
        metavar="DIR",
        help="also write DIR/USER.json5 for each user: its --zenoh-config (mode 600)",
    )
    p.add_argument("--tls-key", default=None, help="the coordinator's TLS private key (PEM)")
    p.add_argument("--tls-cert", default=None, help="the coordinator's TLS certificate (PEM)")
    p.add_argument(
        "--ca", default=None, help="with --clients: the CA certificate clients check it against"
    )
    p.add_argument("--lease-ms", type=int, default=None, help="the coordinator's link lease")
    p.set_defaults(func=cmd_acl)


def cmd_acl(args: argparse.Namespace) -> int:
    from cornerfarm.common.roster import access_control, load_roster

    if (args.tls_key is None) != (args.tls_cert is None):
        raise UsageError("--tls-key and --tls-cert go together")
    roster = load_roster(args.roster)
    passwords, new = _passwords(args.users, roster.members)
    dictionary = args.users_path or str(args.users.resolve())
    config: dict[str, Any] = {
        "access_control": access_control(roster),
        "transport": {"auth": {"usrpwd": {"dictionary_file": dictionary}}},
    }
    if args.tls_key is not None:
        tls = {"listen_private_key": args.tls_key, "listen_certificate": args.tls_cert}
        config["transport"]["link"] = {"tls": tls}
    if args.lease_ms is not None:
        config["transport"].setdefault("link", {})["tx"] = {"lease": args.lease_ms}
    header = f"// The coordinator's Zenoh settings, written by `cornerfarm acl {args.roster}`.\n"
    _write(args.config, header + json.dumps(config, indent=2) + "\n", secret=False)
    _write(args.users, "".join(f"{m.user}:{passwords[m.user]}\n" for m in roster.members))
    if args.clients is not None:
        args.clients.mkdir(parents=True, exist_ok=True)
        for member in roster.members:
            client: dict[str, Any] = {
                "transport": {
                    "auth": {"usrpwd": {"user": member.user, "password": passwords[member.user]}}
                }
            }
            if args.ca is not None:
                client["transport"]["link"] = {"tls": {"root_ca_certificate": args.ca}}
            text = f"// {member.user} ({member.role}): `--zenoh-config` of its processes.\n"
            _write(args.clients / f"{member.user}.json5", text + json.dumps(client, indent=2))
    roles = Counter(str(m.role) for m in roster.members)
    made = len(new)
    print(
        f"wrote {args.config} (access control for {len(roster.members)} users: "
        + ", ".join(f"{n} {role}" for role, n in sorted(roles.items()))
        + f") and {args.users} ({made} new passwords)",
        file=sys.stderr,
    )
    return exitcodes.OK


def _passwords(path: Path, members: Any) -> tuple[dict[str, str], set[str]]:
    """Each user's password: the roster's, else the one in the users file, else new (the
    users given a new one)."""
    known: dict[str, str] = {}
    if path.exists():
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            if not line.strip():
                continue
            user, colon, password = line.partition(":")
            if not colon:
                raise ConfigError(f"{path}:{number}: expected user:password")
            known[user] = password
    out: dict[str, str] = {}
    new: set[str] = set()
    for member in members:
        if member.password is not None:
            out[member.user] = member.password
        elif member.user in known:
            out[member.user] = known[member.user]
        else:
            out[member.user] = secrets.token_urlsafe(PASSWORD_BYTES)
            new.add(member.user)
    return out, new


def _write(path: Path, text: str, secret: bool = True) -> None:
    """Write whole (beside, then moved in); a file of secrets readable by its owner only."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial")
    fd = os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if secret else 0o644)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(partial, path)
