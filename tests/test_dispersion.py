"""The dispersion of games: about 1 for binomial games, the beta-binomial's factor for
overdispersed ones; and the benchmark that reads it from a campaign's ledger."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cornerfarm.common.stats.dispersion import dispersion
from cornerfarm.common.stats.draws import game_successes

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_dispersion.py"


@pytest.mark.parametrize("factor", [1.0, 1.3, 2.0])
def test_the_index_finds_the_games_dispersion(factor: float) -> None:
    rng = np.random.default_rng(5)
    games = {
        ("c", f, o): [(37, game_successes(rng, 37, rate, factor)) for _ in range(60)]
        for f, o, rate in (("F1", "A", 0.3), ("F2", "A", 0.1), ("F1", "B", 0.45))
    }
    found = dispersion(games)
    lo, hi = found.interval()
    assert found.dof == 3 * 59 and lo <= factor <= hi, (found.index, lo, hi)
    if factor == 1.0:
        assert found.p_value > 0.01
    elif factor == 2.0:
        assert found.p_value < 1e-6


def test_pairings_with_no_spread_are_left_out_and_counted() -> None:
    found = dispersion({("c", "F1", "A"): [(37, 0), (37, 0)], ("c", "F2", "A"): [(37, 3)]})
    assert found.pairings == () and found.skipped == 2 and np.isnan(found.index)


def test_the_benchmark_reads_a_campaigns_ledger(tmp_path: Path) -> None:
    """On a demo's database (binomial synthetic games) the pooled index is about 1."""
    db = tmp_path / "demo.db"
    done = subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", "demo", "--db", str(db)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    shown = subprocess.run(
        [sys.executable, str(BENCH), "--db", str(db), "--markdown", str(tmp_path / "d.md")],
        capture_output=True, text=True, timeout=120, check=True,
    )  # fmt: skip
    pooled = next(line for line in shown.stdout.splitlines() if "**pooled**" in line)
    index = float(pooled.split("**")[3])
    assert 0.8 < index < 1.2, pooled
    assert (tmp_path / "d.md").read_text() == shown.stdout
