"""A user's mistakes get one line naming the problem and the documented exit code, never
a traceback; nothing is replaced by surprise; an interrupted campaign says so (130)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from .farmkit import free_port, start_coordinator, write_campaign
from .rcgfixtures import StagedCorner, write_log
from .test_selector import PACKED

INTERRUPTED = 130


def run(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", *map(str, args)],
        cwd=cwd, capture_output=True, text=True, timeout=180, check=False,
    )  # fmt: skip
    assert "Traceback" not in done.stderr, done.stderr
    return done


@pytest.fixture(scope="module")
def finished_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished campaign's database, made by `cornerfarm demo` on a small campaign."""
    tmp = tmp_path_factory.mktemp("demo")
    campaign = write_campaign(tmp, free_port())
    done = run("demo", "--quiet", "--campaign", campaign, "--db", "farm.db", cwd=tmp)
    assert done.returncode == 0, done.stderr
    return tmp / "farm.db"


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (("table", "--db", "{db}", "--out", "nodir/t.csv"), 1, "cannot use nodir/t.csv: No such"),
        (("table",), 2, "give --db PATH or --connect ENDPOINT"),
        (("table", "--db", "none.db"), 6, "none.db: no such campaign database"),
        (("table", "--db", "{db}", "--per-team"), 5, "no team's own best differs"),
        (("plot", "--db", "{db}", "--out", "notes.txt"), 1, "notes.txt is a file"),
        (("plot", "--db", "{db}", "--out", "post.png"), 1, "looks like an image file"),
        (("select", "--db", "{db}", "--live", "nohost"), 2, "--live takes HOST:PORT"),
        (("select", "--db", "{db}", "--log", "."), 2, "--log . is a directory"),
        (("select", "--db", "{db}", "--log", "g.rcg", "--live", "h:1"), 2, "or --live HOST"),
        (("select", "--db", "{db}", "--live", "127.0.0.1:9"), 2, "--live needs --us OURS"),
        (
            (
                "select",
                "--db",
                "{db}",
                "--live",
                "127.0.0.1:9",
                "--us",
                "A",
                "--print",
                "formation-dir",
            ),
            5,
            "have no formation_dir or formation_file",
        ),
        (("select", "--db", "none.db", "--team", "x"), 6, "no such campaign database"),
        (("select", "--db", "{db}", "--team", "Stranger"), 5, "unknown team 'Stranger'"),
        (("worker",), 2, "the following arguments are required: --connect"),
        (("worker", "--connect", "127.0.0.1:7447"), 2, "needs its protocol: e.g. tcp/"),
        (("worker", "--connect", "tcp/127.0.0.1:1", "--slots", "0"), 2, "integer or 'auto'"),
        (("worker", "--connect", "tcp/127.0.0.1:1", "--cfg", "nocolon"), 2, "expected KEY:VALUE"),
        (("worker", "--connect", "tcp/127.0.0.1:1", "--id", "a/b"), 2, "cannot be a worker id"),
        (("worker", "--connect", "tcp/127.0.0.1:1", "--lease-ms", "-5"), 2, "positive integer"),
        (("demo", "--workers", "0"), 2, "--workers: expected a positive integer"),
        (("validate", "--delta", "2"), 2, "strictly between 0 and 1"),
        (("cluster", "x.rcg", "--threshold", "-1"), 2, "--threshold: expected a number >= 0"),
        (("table", "--connect", "nohost"), 2, "needs its protocol"),
        (("monitor", "--connect", "tcp/127.0.0.1:1", "--once"), 4, "cannot connect to"),
        (("monitor", "--connect", "tcp/127.0.0.1:1", "--web", "--port", "0"), 2, "--port"),
        (("table", "--connect", "tcp/127.0.0.1:1"), 4, "cannot connect to"),
        (("coordinator", "missing.yaml"), 3, "missing.yaml"),
        (("coordinator", "{campaign}", "--db", "notes.txt"), 6, "notes.txt"),
        (("validate", "--no-such-option"), 2, "unrecognized arguments"),
        (("validate", "--json", "notes.txt"), 1, "notes.txt exists and was not written by"),
        (("validate", "--plot", "nodir/v.png"), 1, "--plot nodir/v.png: no directory nodir"),
        (("cluster", "missing.rcg"), 1, "corner kicks to cluster: the log is not readable"),
        (("cluster", "x.rcg", "--out", "c.yaml", "--matrix", "c.yaml"), 2, "are both c.yaml"),
        (("cluster", "x.rcg", "--workers", "0"), 2, "--workers: expected a positive integer"),
        (("table", "--db", "{db}", "--out", "notes.yaml"), 1, "notes.yaml exists and was not"),
        (("table", "--connect", "tcp/127.0.0.1:9", "--per-team"), 2, "--per-team reads the"),
        (("validate", "--plot", "notes"), 2, "give a path ending .png"),
        (("validate", "--json", "."), 2, "--json . is a directory"),
        (("validate", "--bins", "200"), 2, "bins must be at most"),
        (("coordinator", "{campaign}", "--listen", "foo"), 2, "needs its protocol"),
        (
            ("coordinator", "{campaign}", "--listen", "tcp/127.0.0.1:99999"),
            2,
            "the port must be a number from 0 to 65535, got '99999'",
        ),
        (("table", "--db", "{db}", "--team", "x"), 2, "--team selects rows of the strategy"),
        (("cluster", "."), 1, "no game log in . (directories are searched for *.rcg, *.rcg.gz"),
    ],
)
def test_a_mistake_is_one_line_and_its_code(
    tmp_path: Path, finished_db: Path, args: tuple[str, ...], code: int, message: str
) -> None:
    (tmp_path / "notes.txt").write_text("mine\n")
    (tmp_path / "notes.yaml").write_text("campaign: mine\n")
    (tmp_path / "notes").write_text("mine\n")
    campaign = finished_db.parent / "campaign.yaml"
    done = run(*(a.format(db=finished_db, campaign=campaign) for a in args), cwd=tmp_path)
    assert done.returncode == code, (done.returncode, done.stderr)
    assert message in done.stderr
    assert not (tmp_path / "post.png").exists()
    assert (tmp_path / "notes.txt").read_text() == "mine\n"
    assert (tmp_path / "notes.yaml").read_text() == "campaign: mine\n"
    assert (tmp_path / "notes").read_text() == "mine\n"


def test_cluster_refuses_a_bad_plot_directory_before_reading_any_log(tmp_path: Path) -> None:
    (tmp_path / "README.md").write_text("mine\n")
    done = run("cluster", "missing-log.rcg", "--plot", "README.md", cwd=tmp_path)
    assert done.returncode == 1 and "README.md is a file" in done.stderr


def test_cluster_says_when_its_logs_hold_no_defended_corner(tmp_path: Path) -> None:
    write_log(tmp_path / "g.rcg", [], right="Pack")
    done = run("cluster", "g.rcg", "missing.rcg", cwd=tmp_path)
    assert done.returncode == 1
    assert "skipped missing.rcg: cannot open the game log" in done.stderr
    assert "1 log read, 2 teams named, none defending a corner kick" in done.stderr


def test_cluster_replaces_only_its_own_outputs_unless_forced(tmp_path: Path) -> None:
    write_log(tmp_path / "g.rcg", [StagedCorner(PACKED)], right="Pack")
    (tmp_path / "clusters.yaml").write_text("my notes\n")
    refused = run("cluster", "g.rcg", cwd=tmp_path)
    assert refused.returncode == 1
    assert "clusters.yaml exists and was not written by this command" in refused.stderr
    assert (tmp_path / "clusters.yaml").read_text() == "my notes\n"
    assert run("cluster", "g.rcg", "--force", cwd=tmp_path).returncode == 0
    assert run("cluster", "g.rcg", cwd=tmp_path).returncode == 0  # its own: replaced


def test_demo_keeps_another_campaigns_database(tmp_path: Path, finished_db: Path) -> None:
    before = finished_db.read_bytes()
    done = run("demo", "--quiet", "--db", finished_db, cwd=tmp_path)
    assert done.returncode == 1 and "add --force to replace it" in done.stderr
    assert finished_db.read_bytes() == before


def test_demo_keeps_a_coordinators_database_of_its_own_campaign(tmp_path: Path) -> None:
    from cornerfarm.common.campaign.loader import example_path, load_campaign
    from cornerfarm.coordinator.service import open_store

    open_store(load_campaign(example_path("paper.yaml")), tmp_path / "farm.db").close()
    before = (tmp_path / "farm.db").read_bytes()
    done = run("demo", "--quiet", "--db", "farm.db", cwd=tmp_path)
    assert done.returncode == 1 and "add --force to replace it" in done.stderr
    assert (tmp_path / "farm.db").read_bytes() == before
    empty = run("table", "--db", "farm.db", "--per-team", cwd=tmp_path)
    assert empty.returncode == 5 and "empty: no game folded yet" in empty.stderr


def test_a_coordinator_resuming_a_demo_database_takes_it_over(tmp_path: Path) -> None:
    from cornerfarm.common.campaign.loader import example_path, load_campaign
    from cornerfarm.coordinator.service import WRITTEN_BY, open_store

    campaign = load_campaign(example_path("paper.yaml"))
    open_store(campaign, tmp_path / "farm.db", demo=True).close()
    store = open_store(campaign, tmp_path / "farm.db")  # as `cornerfarm coordinator` does
    assert store.meta(WRITTEN_BY) is None
    store.close()
    assert run("demo", "--quiet", "--db", "farm.db", cwd=tmp_path).returncode == 1


def test_cluster_reads_a_partition_file_strictly(tmp_path: Path) -> None:
    from cornerfarm.common.opponents.partition import default_partition

    blocks, rest = (json.dumps(v) for v in default_partition().to_dict().values())
    for text, code, message in [
        (f'{{"partition": {{"blocks": {blocks}, "rest": {rest}, "rest": {rest}}}}}', 3,
         "key 'partition.rest': given twice"),
        (f'{{"partition": {{"blocks": {blocks}, "rest": {rest}, ~: 1, 1.5: 2}}}}', 3,
         "unknown key(s) ['1.5', 'None']"),
    ]:  # fmt: skip
        (tmp_path / "p.yaml").write_text(text)
        done = run("cluster", "--partition", "p.yaml", "x.rcg", cwd=tmp_path)
        assert done.returncode == code and message in done.stderr, done.stderr


def test_a_closed_pipe_ends_quietly(tmp_path: Path, finished_db: Path) -> None:
    process = subprocess.Popen(
        [sys.executable, "-m", "cornerfarm.cli.main", "table", "--db", str(finished_db),
         "--format", "json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    process.stdout.close()  # type: ignore[union-attr]
    _, err = process.communicate(timeout=60)
    assert b"Traceback" not in err and b"BrokenPipe" not in err, err
    assert process.returncode == 0


def test_an_interrupted_campaign_says_so_and_exits_130(tmp_path: Path) -> None:
    campaign = write_campaign(tmp_path, free_port())
    coordinator = start_coordinator(campaign, tmp_path)  # no worker: it cannot finish
    time.sleep(0.5)
    os.killpg(coordinator.pid, signal.SIGINT)
    assert coordinator.wait(timeout=30) == INTERRUPTED
    text = (tmp_path / "coordinator.log").read_text()
    assert "resumable with the same command" in text
    assert "cluster  formation" not in text  # no table shaped like a finished one


def test_a_worker_leaves_no_empty_spool_behind(tmp_path: Path) -> None:
    port = free_port()
    campaign = write_campaign(tmp_path, port)
    coordinator = start_coordinator(campaign, tmp_path)
    name = f"tidy{os.getpid()}"
    spool = Path(tempfile.gettempdir()) / f"cornerfarm-spool-{name}.db"
    done = run(
        "worker", "--connect", f"tcp/127.0.0.1:{port}", "--id", name, "--exit-when-done",
        cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert f"worker {name}: stopped" in done.stderr
    assert not spool.exists() and not Path(f"{spool}-wal").exists()
    assert coordinator.wait(timeout=60) == 0


def test_a_demo_stopped_by_sigterm_leaves_no_worker_and_no_directory(tmp_path: Path) -> None:
    scratch = set(Path(tempfile.gettempdir()).glob("cornerfarm-demo-*"))
    demo = subprocess.Popen(
        [sys.executable, "-m", "cornerfarm.cli.main", "demo", "--quiet", "--db", "d.db"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(4)  # its workers are playing
    demo.send_signal(signal.SIGTERM)
    _, err = demo.communicate(timeout=60)
    assert demo.returncode == INTERRUPTED, err
    assert "Traceback" not in err and "interrupted" in err
    assert set(Path(tempfile.gettempdir()).glob("cornerfarm-demo-*")) == scratch
    lingering = [
        pid for pid in os.listdir("/proc")
        if pid.isdigit() and b"demo-w" in _cmdline(pid) and b"cornerfarm" in _cmdline(pid)
    ]  # fmt: skip
    assert lingering == []


def _cmdline(pid: str) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def test_a_strangers_replies_on_the_bus_give_a_message_not_a_traceback(tmp_path: Path) -> None:
    """Anyone can answer the table and progress keys: a reply that is not what the
    coordinator sends is refused (table: exit 4, named), or skipped (monitor)."""
    from cornerfarm.common.bus import BusConfig, open_session

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"

    def answer(query, body: bytes, key: str | None = None) -> None:
        query.reply(key or str(query.key_expr), body)
        query.drop()

    def progress(query) -> None:
        query.reply("cornerfarm/progress/cluster/x", b"[1, 2]")
        query.reply("cornerfarm/progress/worker/y", b"not json")
        query.reply("cornerfarm/progress/summary", b'{"campaign": "c", "games_done": 3}')
        query.drop()

    with open_session(BusConfig(mode="router", listen=(endpoint,))) as router:
        router.declare_queryable("cornerfarm/table", lambda q: answer(q, b"[1, 2]"))
        router.declare_queryable("cornerfarm/progress/**", progress)
        done = run("table", "--connect", endpoint, cwd=tmp_path)
        assert done.returncode == 4, done.stderr
        assert "is not an association table" in done.stderr
        done = run("monitor", "--connect", endpoint, "--once", "--json", cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        state = json.loads(done.stdout)
        assert state["summary"]["games_done"] == 3 and state["clusters"] == {}


def test_a_start_that_fails_names_what_to_change_and_leaves_no_new_file(tmp_path: Path) -> None:
    """A coordinator whose port is taken makes no database; a web page whose port is
    taken names the port and --port."""
    from .farmkit import free_port, start_coordinator, stop, write_campaign

    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    try:
        campaign = write_campaign(tmp_path, port)
        done = run("coordinator", campaign, "--db", tmp_path / "new.db", cwd=tmp_path)
        assert done.returncode == 4 and "choose another with --listen" in done.stderr
        assert not list(tmp_path.glob("new.db*"))
        other = free_port()
        (tmp_path / "b").mkdir()
        coordinator = start_coordinator(write_campaign(tmp_path / "b", other), tmp_path / "b")
        try:
            web = run("monitor", "--connect", f"tcp/127.0.0.1:{other}", "--web", "--port",
                      str(port), cwd=tmp_path)  # fmt: skip
        finally:
            stop(coordinator)
        assert web.returncode == 2, web.stderr
        assert f"cannot serve on 127.0.0.1:{port}" in web.stderr and "--port" in web.stderr
        assert "Traceback" not in web.stderr
    finally:
        taken.close()
