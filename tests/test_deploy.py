"""The deployment files: systemd units, the Ansible playbook and its templates.

Checked without touching any host: `systemd-analyze verify` on the units,
`ansible-playbook --syntax-check` on the playbook, the templates rendered with the
example settings and read back by Zenoh and by cornerfarm's own argument parser.
Each check is skipped, with the reason, where its tool is absent.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml
import zenoh

from cornerfarm.cli.main import build_parser

DEPLOY = Path(__file__).resolve().parent.parent / "deploy"
UNITS = DEPLOY / "systemd"
ANSIBLE = DEPLOY / "ansible"
INSTALLED = "/opt/cornerfarm/venv/bin/cornerfarm"


def tool(name: str) -> str:
    """The path of `name`, looked for beside this Python too; skip the test without it."""
    here = Path(sys.executable).parent / name
    found = str(here) if here.exists() else shutil.which(name)
    if found is None:
        pytest.skip(f"{name} is not installed (pip install ansible-core / apt install systemd)")
    return found


def cornerfarm_binary() -> str:
    return str(Path(sys.executable).parent / "cornerfarm")


@pytest.mark.parametrize("unit", ["cornerfarm-worker@.service", "cornerfarm-coordinator.service"])
def test_systemd_units_verify(tmp_path: Path, unit: str) -> None:
    analyze = tool("systemd-analyze")
    if not Path(cornerfarm_binary()).exists():
        pytest.skip("the cornerfarm command is not installed beside this Python")
    text = (UNITS / unit).read_text().replace(INSTALLED, cornerfarm_binary())
    name = unit.replace("@.", "@1.")
    (tmp_path / name).write_text(text)
    if "@" in unit:
        (tmp_path / unit).write_text(text)
    done = subprocess.run(
        [analyze, "verify", f"./{name}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    complaints = [
        line for line in (done.stdout + done.stderr).splitlines() if name.split("@")[0] in line
    ]
    assert done.returncode == 0 and not complaints, done.stdout + done.stderr


def unit_exec(unit: str) -> list[str]:
    """The ExecStart command line of a unit, continuation lines joined."""
    text = (UNITS / unit).read_text().replace("\\\n", " ")
    (line,) = [line for line in text.splitlines() if line.startswith("ExecStart=")]
    return shlex.split(line.removeprefix("ExecStart="))


@pytest.mark.parametrize(
    ("unit", "expected"),
    [
        (
            "cornerfarm-worker@.service",
            {
                "command": "worker",
                "slots": "auto",
                "lease_ms": 3000,
                "id": "lab-pc01-1",
                "campaign": Path("/etc/cornerfarm/campaign.yaml"),
            },
        ),
        ("cornerfarm-coordinator.service", {"command": "coordinator", "serve": True}),
    ],
)
def test_unit_command_lines_parse_with_the_example_settings(
    tmp_path: Path, unit: str, expected: dict[str, Any]
) -> None:
    """Every flag the units pass exists, and the settings land where they should."""
    settings = example_settings()
    env_name = "worker.env" if "worker" in unit else "coordinator.env"
    env = parse_env(render(env_name, settings))
    argv: list[str] = []
    for a in unit_exec(unit):
        if whole := re.fullmatch(r"\$(\w+)", a):  # systemd: $NAME is the value's words
            argv.extend(env[whole[1]].split())
            continue
        a = re.sub(r"\$\{(\w+)\}", lambda m: env[m[1]], a)
        argv.append(a.replace("%H", "lab-pc01").replace("%i", "1"))
    assert argv[0] == INSTALLED
    args = vars(build_parser().parse_args(argv[1:]))
    for key, value in expected.items():
        assert args[key] == value, (key, args)


def test_playbook_syntax(tmp_path: Path) -> None:
    playbook = tool("ansible-playbook")
    done = subprocess.run(
        [playbook, "--syntax-check", "-i", "inventory.example.ini", "playbook.yml"],
        cwd=ANSIBLE,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "ANSIBLE_HOME": str(tmp_path), "ANSIBLE_LOCAL_TEMP": str(tmp_path)},
    )
    assert done.returncode == 0, done.stdout + done.stderr


# -- templates --------------------------------------------------------------------------
def example_settings() -> dict[str, Any]:
    values = yaml.safe_load((ANSIBLE / "group_vars" / "all.example.yml").read_text())
    values["inventory_hostname"] = "lab-pc01"
    return values


def render(template: str, values: dict[str, Any]) -> str:
    """Render a playbook template as Ansible would (its filters `bool`, `to_json`)."""
    jinja2 = pytest.importorskip("jinja2", reason="jinja2 comes with ansible-core")
    env = jinja2.Environment(undefined=jinja2.StrictUndefined, keep_trailing_newline=True)
    env.filters["bool"] = lambda v: v if isinstance(v, bool) else str(v).lower() in ("yes", "true")
    env.filters["to_json"] = json.dumps
    context = dict(values)
    for _ in range(3):  # settings refer to settings (coordinator_endpoint)
        context = {
            k: env.from_string(v).render(context) if isinstance(v, str) else v
            for k, v in context.items()
        }
    return env.from_string((ANSIBLE / "templates" / f"{template}.j2").read_text()).render(context)


def parse_env(text: str) -> dict[str, str]:
    pairs = [line.split("=", 1) for line in text.splitlines() if line and line[0] != "#"]
    return {key: value for key, value in pairs}


HOSTS = {"lab-pc01": "pc01-secret", "lab-pc02": "pc02-secret"}


def host_settings(per_host: bool) -> dict[str, Any]:
    """The example settings, seen from worker host lab-pc01, with two worker hosts."""
    values = {**example_settings(), "worker_host_users": per_host, "worker_password": "pc01-secret"}
    values["ansible_facts"] = {"hostname": "lab-pc01"}
    values["groups"] = {"workers": list(HOSTS)}
    values["hostvars"] = {
        h: {"ansible_facts": {"hostname": h}, "worker_password": pw} for h, pw in HOSTS.items()
    }
    return values


@pytest.mark.parametrize("per_host", [False, True])
@pytest.mark.parametrize("tls", [True, False])
def test_rendered_worker_settings_are_a_valid_zenoh_config(tls: bool, per_host: bool) -> None:
    settings = {**host_settings(per_host), "cornerfarm_tls": tls}
    conf = zenoh.Config.from_json5(render("worker.json5", settings))
    usrpwd = json.loads(conf.get_json("transport/auth/usrpwd"))
    assert usrpwd["user"] == ("lab-pc01" if per_host else "worker")
    assert usrpwd["password"] == ("pc01-secret" if per_host else "change-me")
    tls_keys = json.loads(conf.get_json("transport/link/tls"))
    assert (tls_keys.get("root_ca_certificate") is not None) == tls


@pytest.mark.parametrize("per_host", [False, True])
def test_the_roster_lists_every_user_and_acl_makes_the_coordinators_settings(
    tmp_path: Path, per_host: bool
) -> None:
    """What the playbook runs on the coordinator: the rendered roster through `cornerfarm
    acl`, whose output Zenoh reads, with every user in the users file."""
    from cornerfarm.common.roster import load_roster

    roster = tmp_path / "roster.yaml"
    roster.write_text(render("roster.yaml", host_settings(per_host)))
    users = {m.user: m for m in load_roster(roster).members}
    expected = {"worker", "laptop", "team", *(HOSTS if per_host else ())}
    assert set(users) == expected
    if per_host:
        assert users["lab-pc02"].host == "lab-pc02" and users["lab-pc02"].password == "pc02-secret"
    done = subprocess.run(
        [cornerfarm_binary(), "acl", str(roster), "--config", str(tmp_path / "c.json5"),
         "--users", str(tmp_path / "users.txt"), "--lease-ms", "3000",
         "--tls-key", "/etc/cornerfarm/coordinator.key",
         "--tls-cert", "/etc/cornerfarm/coordinator.pem"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    conf = zenoh.Config.from_file(str(tmp_path / "c.json5"))
    assert json.loads(conf.get_json("access_control/enabled")) is True
    assert json.loads(conf.get_json("transport/link/tls/listen_certificate")).endswith(".pem")
    lines = (tmp_path / "users.txt").read_text().split()
    assert {line.split(":")[0] for line in lines} == expected


def test_rendered_worker_settings_name_the_coordinator_and_the_game_paths() -> None:
    env = parse_env(render("worker.env", example_settings()))
    assert env["CORNERFARM_CONNECT"] == "tls/lab-server:7447"
    assert env["CORNERFARM_RCSSSERVER"] == "/usr/local/bin/rcssserver"
    assert env["CORNERFARM_HELIOS_DIR"].endswith("/build/bin")  # where sample_player is
    assert {"CORNERFARM_FORMATIONS", "CORNERFARM_OPPONENTS"} <= set(env)
    assert env["CORNERFARM_WORKER_ARGS"] == "--campaign /etc/cornerfarm/campaign.yaml"
    unchecked = parse_env(render("worker.env", {**example_settings(), "worker_check_campaign": 0}))
    assert unchecked["CORNERFARM_WORKER_ARGS"] == ""
    extra = {**example_settings(), "worker_env": {"CORNERFARM_DEFENCES": "/data/d"}}
    assert parse_env(render("worker.env", extra))["CORNERFARM_DEFENCES"] == "/data/d"
