"""The system validation, as a function and as the `cornerfarm validate` command."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.policy import DecisionPolicy
from cornerfarm.common.stats.validation import ValidationSettings, draw_pairs, run_validation

FIELDS = {"low", "high", "label", "pairs", "correct", "wrong", "undecided", "equal"}
FIELDS |= {"mean_steps", "max_steps"}


def test_pairs_fall_in_their_bins() -> None:
    import numpy as np

    settings = ValidationSettings(pairs_per_bin=200, bins=5)
    t1, t2, bins = draw_pairs(settings, np.random.default_rng(0))
    gap = np.abs(t1 - t2)
    assert np.all(gap >= bins * 0.01 - 1e-12) and np.all(gap < (bins + 1) * 0.01)
    assert 0.4 < np.mean(t1 > t2) < 0.6  # the better one is on either side


def test_report_per_bin_is_complete_and_reproducible() -> None:
    settings = ValidationSettings(pairs_per_bin=40, seed=5)
    report = run_validation(settings)
    again = run_validation(settings)
    other = run_validation(ValidationSettings(pairs_per_bin=40, seed=6))
    assert [b.__dict__ for b in report.bins] == [b.__dict__ for b in again.bins]
    assert [b.__dict__ for b in report.bins] != [b.__dict__ for b in other.bins]
    assert report.bins[0].label == "equal" and report.bins[1].label == "0.01-0.02"
    for b in report.bins:
        assert b.pairs == 40
        assert b.correct + b.wrong + b.undecided == pytest.approx(1.0)
        if b.mean_steps is not None:
            assert 1 <= b.mean_steps <= b.max_steps <= settings.max_steps
    # Large differences are ordered almost always; tiny ones mostly stay undecided.
    assert report.bins[-1].correct >= 0.9
    assert report.bins[0].undecided >= 0.4


@pytest.mark.parametrize("allocation", ["blocks", "top-two"])
@pytest.mark.parametrize("threshold", ["proven", "heuristic"])
def test_glr_makes_few_errors(allocation: str, threshold: str) -> None:
    """Decided pairs are rarely wrong; the proven threshold needs more samples to decide
    (150 steps of 20 kicks), the heuristic one decides within 50."""
    steps = 150 if threshold == "proven" else 50
    settings = ValidationSettings(
        pairs_per_bin=100,
        bins=10,
        max_steps=steps,
        rule="glr",
        allocation=allocation,
        policy=DecisionPolicy(threshold=threshold),
    )
    report = run_validation(settings)
    decided_wrong = sum(b.wrong * b.pairs for b in report.bins[2:])
    assert decided_wrong <= 0.05 * 800
    assert report.bins[-1].correct > 0.5


def test_progress_is_reported_per_step() -> None:
    seen: list[tuple[int, int]] = []
    run_validation(ValidationSettings(max_steps=7), lambda done, total: seen.append((done, total)))
    assert seen[-1] == (7, 7) and all(total == 7 for _, total in seen)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(n=0), "n must be"),
        (dict(max_steps=-3), "max_steps"),
        (dict(bins=45), "bins must be at most 40"),
        (dict(rule="bayes"), "rule"),
        (dict(allocation="uniform"), "allocation"),
        (dict(opponents=2), "played as games: give games"),
        (dict(dispersion=1.3), "played as games: give games"),
        (dict(games=1), "games must be 0"),
        (dict(games=37, spread=0.7), "spread must be within"),
        (dict(games=37, dispersion=0.5), "dispersion must be within"),
    ],
)
def test_bad_settings_are_refused(kwargs, message) -> None:
    with pytest.raises(InvalidInputError, match=message):
        ValidationSettings(**kwargs)


def cornerfarm(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_validate_command_writes_table_json_and_figure(tmp_path: Path) -> None:
    out, png = tmp_path / "v.json", tmp_path / "v.png"
    done = cornerfarm("validate", "--pairs-per-bin", "20", "--json", str(out), "--plot", str(png))
    assert done.returncode == 0, done.stderr
    assert "difference" in done.stdout and "equal" in done.stdout
    assert "0.09-0.10" in done.stdout
    data = json.loads(out.read_text())
    assert data["settings"]["pairs_per_bin"] == 20 and data["settings"]["rule"] == "paper"
    assert len(data["bins"]) == 10 and set(data["bins"][0]) == FIELDS
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    again = cornerfarm("validate", "--pairs-per-bin", "20", "--json", str(tmp_path / "w.json"))
    assert again.returncode == 0 and again.stdout.splitlines()[:-1] == done.stdout.splitlines()[:-1]
    assert json.loads((tmp_path / "w.json").read_text())["bins"] == data["bins"]


@pytest.mark.parametrize(
    "args", [("--rule", "bayes"), ("--n", "0"), ("--allocation", "uniform"), ("--bins", "x")]
)
def test_validate_command_refuses_bad_arguments(args: tuple[str, ...]) -> None:
    done = cornerfarm("validate", *args)
    assert done.returncode == 2
    assert "invalid" in done.stderr or "expected" in done.stderr


def test_validate_command_reports_unwritable_output(tmp_path: Path) -> None:
    done = cornerfarm("validate", "--json", str(tmp_path / "missing" / "v.json"))
    assert done.returncode == 1 and "no directory" in done.stderr
    assert done.stdout == ""  # refused before the run: no table was printed


def test_clusters_of_several_opponents_and_overdispersed_games_are_validated() -> None:
    """Pairs as clusters of three opponents met in turn, games of 37 kicks varying 1.3
    times the binomial variance, the odds rule counting games: it errs on none."""
    policy = DecisionPolicy(rule="odds", unit="game")
    settings = ValidationSettings(
        n=1, max_steps=300, pairs_per_bin=15, rule="odds", allocation="balanced",
        games=37, opponents=3, spread=0.15, dispersion=1.3, policy=policy,
    )  # fmt: skip
    report = run_validation(settings)
    assert all(b.wrong == 0.0 for b in report.bins)
    assert report.bins[-1].correct > 0.9
    assert report.to_json()["settings"]["opponents"] == 3


def test_validate_command_takes_a_cluster_of_opponents() -> None:
    done = cornerfarm(
        "validate", "--rule", "odds", "--allocation", "balanced", "--unit", "game", "--games",
        "37", "--n", "1", "--opponents", "2", "--dispersion", "1.3", "--pairs-per-bin", "3",
        "--max-steps", "60",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "2 opponents (offsets +-0.2) in turn, dispersion 1.3" in done.stdout
    refused = cornerfarm("validate", "--opponents", "2")
    assert refused.returncode == 2 and "give games" in refused.stderr
