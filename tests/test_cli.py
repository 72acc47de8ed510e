"""The `cornerfarm` command: subcommands, exit codes, and a light start for workers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from cornerfarm.cli.main import MODULE_OF, build_parser, log_level

from .farmkit import INTERRUPTED, free_port, start_coordinator, stop, write_campaign


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize(
    ("argv", "level"),
    [
        (["-q", "worker", "--connect", "tcp/h:1", "-q"], 40),
        (["-v", "coordinator", "c.yaml", "-v"], 10),
        (["worker", "--connect", "tcp/h:1"], 20),
        (["table", "--db", "x"], 30),
    ],
)
def test_log_options_before_and_after_the_command_add_up(argv: list[str], level: int) -> None:
    assert log_level(build_parser().parse_args(argv)) == level


def test_every_subcommand_is_registered_where_it_is_looked_up() -> None:
    parser = build_parser()
    choices = next(a for a in parser._actions if a.dest == "command").choices
    assert set(choices) == set(MODULE_OF)


def test_a_worker_starts_without_the_statistics_stack() -> None:
    code = (
        "import sys\n"
        "from cornerfarm.cli.main import main\n"
        "try:\n    main(['worker', '--help'])\nexcept SystemExit:\n    pass\n"
        "print('scipy' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.stdout.strip().splitlines()[-1] == "False"


@pytest.mark.parametrize(
    ("args", "code", "text"),
    [
        (("bogus",), 2, "invalid choice"),
        (("worker", "--connect", "tcp/127.0.0.1:1", "--cfg", "bogus/key:1"), 3, "bogus/key"),
        (("worker", "--connect", "tcp/127.0.0.1:1", "--slots", "0"), 2, "integer or 'auto'"),
        (("worker", "--connect", "tcp/127.0.0.1:1", "--id", "a b"), 2, "cannot be a worker id"),
        (("table", "--db", "/nonexistent/farm.db"), 6, "no such campaign database"),
        (("coordinator", "/nonexistent/c.yaml"), 3, "cannot read the file"),
    ],
)
def test_bad_input_gets_a_named_error_and_exit_code(args: tuple, code: int, text: str) -> None:
    done = run(*args)
    assert done.returncode == code, done.stderr
    assert text in done.stderr


def test_a_resume_with_a_changed_rope_is_refused_naming_it(tmp_path: Path) -> None:
    """A real coordinator makes the database; started again on the same file with another
    ROPE, it refuses with exit code 6 and names the key, its old and its new value."""
    port = free_port()
    campaign = write_campaign(tmp_path, port, decision={"rope": [-0.015, 0.015]})
    assert stop(start_coordinator(campaign, tmp_path)) == INTERRUPTED
    write_campaign(tmp_path, port, decision={"rope": [-0.05, 0.05]})
    done = run("coordinator", str(campaign))
    assert done.returncode == 6, done.stderr
    assert "decision.rope: [-0.015, 0.015] -> [-0.05, 0.05]" in done.stderr
    assert "Traceback" not in done.stderr


def test_every_command_has_a_description_and_every_option_a_help_text() -> None:
    import argparse

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    lacking = [
        f"{name} {action.option_strings or action.dest}"
        for name, command in commands.choices.items()
        for action in command._actions
        if not action.help and not isinstance(action, argparse._HelpAction)
    ]
    lacking += [
        f"{name}: no description" for name, c in commands.choices.items() if not c.description
    ]
    assert not lacking, lacking
