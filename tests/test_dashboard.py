"""The terminal dashboard fits the terminal: what does not fit is folded into lines."""

from __future__ import annotations

from rich.console import Console

from cornerfarm.cli.dashboard import render


def formation(name: str, games: int, mean: float, status: str = "active") -> dict:
    return {
        "formation": name, "status": status, "games": games, "n": 37 * games,
        "k": int(37 * games * mean), "mean": mean, "hdi": [mean - 0.05, mean + 0.05],
    }  # fmt: skip


SUMMARY = {
    "campaign": "paper", "finished": False, "games_done": 120, "running": 8, "queued": 40,
    "clusters_finished": 1, "clusters": 3, "workers": 6, "slots": 12,
    "games_per_hour": 2400.0, "eta_s": 60.0, "eta_budget_s": 900.0, "rejected": 0,
    "reissued": 1,
}  # fmt: skip
CLUSTERS = {
    c: {
        "cluster": c,
        "formations": [formation(f, 10, 0.2 + 0.1 * i) for i, f in enumerate(("F1", "F2", "F3"))],
        "decided": [{"better": "F3", "worse": "F1", "verdict": "greater", "detail": ""}],
        "association": None,
    }
    for c in ("1", "2", "3")
}
CLUSTERS["4"] = {"cluster": "4", "formations": [formation("F1", 0, 0.5)], "decided": []}
WORKERS = {
    f"lab-pc0{i}": {"worker": f"lab-pc0{i}", "alive": True, "state": "running", "slots": 2,
                    "running": ["j1", "j2"], "done": 20, "last_seen_s": 0.4}
    for i in range(6)
}  # fmt: skip


def lines_of(width: int, height: int | None) -> list[str]:
    console = Console(width=width, record=True, file=open("/dev/null", "w"))  # noqa: SIM115
    size = (width, height) if height else None
    console.print(render(SUMMARY, CLUSTERS, WORKERS, size))
    return console.export_text().splitlines()


def test_everything_shows_on_a_tall_terminal() -> None:
    text = "\n".join(lines_of(120, None))
    assert "lab-pc05" in text and "95% HDI" in text


def test_an_80_by_24_terminal_gets_folded_workers_and_clusters() -> None:
    lines = lines_of(80, 24)
    assert len(lines) <= 24, "\n".join(lines)
    text = "\n".join(lines)
    assert "workers: 6 (6 running), 12 slots, 12 games running" in text
    assert "cluster 1: running, 30 games, leader F3 0.400" in text
    assert "cluster 4: no games yet" in text


def test_names_from_the_bus_are_shown_as_text_not_markup() -> None:
    clusters = {"[/x]": {**CLUSTERS["1"], "cluster": "[/x]"}}
    workers = {"w[x]": {**WORKERS["lab-pc00"], "worker": "w[x]", "running": ["[bold]j"]}}
    console = Console(width=120, record=True, file=open("/dev/null", "w"))  # noqa: SIM115
    console.print(render(SUMMARY, clusters, workers, None))
    text = console.export_text()
    assert "cluster [/x]" in text and "w[x]" in text and "[bold]j" in text


ODD = {
    "worker": "lab-pc03", "cluster": "2", "formation": "F1", "opponent": "ManA", "games": 33,
    "rate": 0.335, "others_rate": 0.236, "log_evidence": 11.2, "threshold": 10.3,
    "direction": "higher",
}  # fmt: skip


def test_an_odd_or_refused_worker_is_shown_with_its_evidence() -> None:
    workers = {
        **WORKERS,
        "lab-pc03": {**WORKERS["lab-pc03"], "odd": [ODD]},
        "lab-pc04": {**WORKERS["lab-pc04"], "refused": "programs/F1: the campaign pins 'ab'"},
    }
    summary = {**SUMMARY, "odd_workers": ["lab-pc03"]}
    console = Console(width=200, record=True, file=open("/dev/null", "w"))  # noqa: SIM115
    console.print(render(summary, CLUSTERS, workers, None))
    text = console.export_text()
    assert "odd workers: lab-pc03" in text
    assert "odd on 2/F1/ManA: 0.335 vs 0.236 over 33 games" in text
    assert "refused: programs/F1: the campaign pins 'ab'" in text
    folded = Console(width=80, record=True, file=open("/dev/null", "w"))  # noqa: SIM115
    folded.print(render(summary, CLUSTERS, workers, (80, 24)))
    assert "2 odd or refused" in folded.export_text()


def test_a_silent_coordinator_and_an_eta_without_evidence_are_said() -> None:
    def text(summary: dict, silent_s: float | None) -> str:
        console = Console(width=250, record=True, file=open("/dev/null", "w"))  # noqa: SIM115
        console.print(render(summary, {}, {}, None, silent_s))
        return console.export_text()

    assert "silent" not in text(SUMMARY, 0.5)
    quiet = text(SUMMARY, 40.0)
    assert "coordinator silent for 40 s" in quiet and "running (as last reported)" in quiet
    assert "silent" not in text({**SUMMARY, "finished": True}, 40.0)  # it said it ended
    early = text({**SUMMARY, "eta_s": None}, None)
    assert "ETA - (too little evidence)" in early
