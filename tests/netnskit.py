"""Hosts of our own for fault tests: Linux network namespaces joined by a bridge.

A `Lab` is one switch namespace holding a bridge and one namespace per host, each
joined to the bridge by a veth pair (`eth0` in the host, `p-NAME` on the switch).
Addresses (10.203.0.0/24) exist only inside these namespaces, so traffic between hosts
crosses the veth links and never leaves the machine. Cutting a link sets the switch
end down: the host keeps its address and its sockets, and simply hears nothing, as
when a cable is pulled.

Names carry the test process's pid, so runs never collide, and a new Lab removes the
namespaces left by runs whose process is gone. Everything needs root.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

PREFIX = "cfarm"
SUBNET = "10.203.0"
COMMAND_TIMEOUT_S = 10.0


def unavailable() -> str | None:
    """Why namespace hosts cannot be built here, or None if they can."""
    if sys.platform != "linux":
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (run the netns tests as root)"
    if shutil.which("ip") is None:
        return "the `ip` command (iproute2) is not installed"
    probe = f"{PREFIX}-{os.getpid()}-probe"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"cannot create a network namespace: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def ip(*args: str) -> str:
    """Run `ip ARGS`; a failure raises with ip's own message."""
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=COMMAND_TIMEOUT_S)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")
    return done.stdout


def remove_stale() -> None:
    """Delete namespaces of earlier runs whose test process no longer exists."""
    for line in ip("netns", "list").splitlines():
        name = line.split()[0] if line.strip() else ""
        match = re.fullmatch(rf"{PREFIX}-(\d+)-.*", name)
        if match and not _alive(int(match.group(1))):
            _delete_namespace(name)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _delete_namespace(name: str) -> None:
    for pid in _pids_in(name):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=COMMAND_TIMEOUT_S)


def _pids_in(namespace: str) -> list[int]:
    done = subprocess.run(
        ["ip", "netns", "pids", namespace], capture_output=True, text=True, timeout=10
    )
    return [int(p) for p in done.stdout.split() if p.isdigit()]


@dataclass
class Host:
    """One namespace host: its name, its address on the lab network, its processes."""

    label: str
    namespace: str
    address: str
    switch_port: str
    processes: list[subprocess.Popen[bytes]] = field(default_factory=list)

    def popen(self, argv: list[str], log: Path | None = None) -> subprocess.Popen[bytes]:
        """Start `argv` inside this host (its own process group; output to `log`)."""
        out = open(log, "ab") if log else subprocess.DEVNULL  # noqa: SIM115
        process = subprocess.Popen(
            ["ip", "netns", "exec", self.namespace, *argv],
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.processes.append(process)
        return process

    def cornerfarm(self, *args: str, log: Path | None = None) -> subprocess.Popen[bytes]:
        return self.popen([sys.executable, "-m", "cornerfarm.cli.main", "-v", *args], log)

    def run(self, *argv: str, timeout: float = COMMAND_TIMEOUT_S) -> subprocess.CompletedProcess:
        return subprocess.run(
            ["ip", "netns", "exec", self.namespace, *argv],
            capture_output=True,
            text=True,
            timeout=timeout,
        )


class Lab:
    """A switch and `workers` + 1 hosts: `coordinator` at .1, `w1`, `w2`, ... at .11, .12, ..."""

    def __init__(self, workers: int = 3) -> None:
        remove_stale()
        self.tag = f"{PREFIX}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.switch = f"{self.tag}-sw"
        self.hosts: dict[str, Host] = {}
        self.cuts = 0
        try:
            ip("netns", "add", self.switch)
            ip("-n", self.switch, "link", "set", "lo", "up")
            ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
            ip("-n", self.switch, "link", "set", "br0", "up")
            self._add_host("coordinator", f"{SUBNET}.1")
            for i in range(1, workers + 1):
                self._add_host(f"w{i}", f"{SUBNET}.{10 + i}")
        except BaseException:
            self.close()
            raise

    def _add_host(self, label: str, address: str) -> None:
        namespace = f"{self.tag}-{label}"
        port = f"p-{label}"[:15]
        ip("netns", "add", namespace)
        host = Host(label, namespace, address, port)
        self.hosts[label] = host
        ip("-n", namespace, "link", "set", "lo", "up")
        ip("-n", self.switch, "link", "add", port, "type", "veth", "peer", "name", "eth0",
           "netns", namespace)  # fmt: skip
        ip("-n", self.switch, "link", "set", port, "master", "br0", "up")
        ip("-n", namespace, "addr", "add", f"{address}/24", "dev", "eth0")
        ip("-n", namespace, "link", "set", "eth0", "up")

    @property
    def coordinator(self) -> Host:
        return self.hosts["coordinator"]

    @property
    def workers(self) -> list[Host]:
        return [h for label, h in self.hosts.items() if label != "coordinator"]

    def reachable(self, source: Host, target: Host, timeout: float = 5.0) -> bool:
        """Whether a TCP packet from `source` gets an answer from `target` (even a refusal)."""
        probe = (
            "import socket,sys\n"
            "s=socket.socket(); s.settimeout(1)\n"
            f"try: s.connect(('{target.address}', 9))\n"
            "except ConnectionRefusedError: sys.exit(0)\n"
            "except OSError: sys.exit(1)\n"
        )
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if source.run(sys.executable, "-c", probe).returncode == 0:
                return True
        return False

    def cut(self, host: Host) -> None:
        """Pull the host's cable: its switch port goes down."""
        ip("-n", self.switch, "link", "set", host.switch_port, "down")
        self.cuts += 1

    def restore(self, host: Host) -> None:
        ip("-n", self.switch, "link", "set", host.switch_port, "up")

    def close(self) -> None:
        """Kill whatever still runs in the lab's hosts, then delete every namespace."""
        for host in self.hosts.values():
            for process in host.processes:
                if process.poll() is None:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(process.pid, signal.SIGKILL)
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        process.wait(timeout=5)
            _delete_namespace(host.namespace)
        _delete_namespace(self.switch)

    def __enter__(self) -> Lab:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def lab_names() -> list[str]:
    """Namespaces of this test process (to check that clean-up left none)."""
    mine = f"{PREFIX}-{os.getpid()}-"
    return [
        line.split()[0]
        for line in ip("netns", "list").splitlines()
        if line.strip() and line.startswith(mine)
    ]
