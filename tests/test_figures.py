"""`cornerfarm plot` on a real campaign database: the posterior figures, drawn from the
store's typed posteriors under the campaign's prior and HDI mass."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from cornerfarm.common.campaign.loader import load_campaign
from cornerfarm.coordinator.store import Store

from .farmkit import write_campaign

TOKEN = "5" * 32
PNG = b"\x89PNG\r\n\x1a\n"


def test_plot_draws_every_cluster_from_the_store(tmp_path: Path) -> None:
    campaign = load_campaign(write_campaign(tmp_path, 7447))
    db = tmp_path / "farm.db"
    store = Store.create_or_resume(db, campaign)
    with store.transaction():
        for seed, (formation, k) in enumerate((("F1", 5), ("F2", 20), ("F1", 7))):
            job = store.jobs.add_job("A", formation, "a1", seed, False, 0.0)
            job = store.jobs.lease(job.job_id, "w1", 60.0, 0.0, TOKEN)
            store.fold(job, 37, k, {"goal": k, "out": 37 - k}, "w1", {}, 1.0)
    posteriors = store.beta_posteriors("A")
    assert (posteriors[("A", "F1")].a, posteriors[("A", "F1")].b) == (2 + 12, 2 + 74 - 12)
    assert posteriors[("A", "F1")].games == 2 and posteriors[("A", "F1")].mass == 0.95
    store.close()

    out = tmp_path / "plots"
    done = subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", "plot", "--db", str(db), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    written = sorted(p.name for p in out.iterdir())
    assert written == ["posterior-cluster-A.png", "posterior-cluster-B.png", "posteriors.png"]
    assert all((out / name).read_bytes()[:8] == PNG for name in written)
    assert done.stdout.split() == [str(out / name) for name in (written[0], written[1], written[2])]
