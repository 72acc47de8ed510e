"""The web dashboard in a real headless browser, against a running farm (skipped, saying
why, where Chromium, its driver or selenium is absent; `.ci/run` installs them)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from .farmkit import free_port, start_coordinator, start_worker, stop, wait_for, write_campaign

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None or DRIVER is None,
    reason="no Chromium or chromedriver (Debian: apt-get install chromium chromium-driver)",
)
SCREENSHOT = os.environ.get("CORNERFARM_DASHBOARD_SCREENSHOT")
"""Where to keep a screenshot of the page (docs/dashboard.png is made this way)."""


def browser(tmp: Path):  # type: ignore[no-untyped-def]
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM  # type: ignore[assignment]
    for flag in (
        "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--no-first-run", "--window-size=1280,900", f"--user-data-dir={tmp / 'chromium'}",
    ):  # fmt: skip
        options.add_argument(flag)
    return webdriver.Chrome(options=options, service=webdriver.ChromeService(DRIVER))


def refuse(name: str) -> float:
    raise AssertionError(f"{name} in what should be JSON")


def strangers_publish(port: int) -> None:
    """Progress samples a stranger could put on the bus: markup in a number, a cluster of
    no shape, numbers JSON cannot write."""
    from cornerfarm.common.bus import BusConfig, open_session

    bus = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
    img = "<img src=x onerror=\"document.title='PWNED'\">"
    with open_session(bus) as session:
        session.put("cornerfarm/progress/worker/evil", json.dumps({"worker": "evil", "slots": img}))
        session.put("cornerfarm/progress/cluster/zz", json.dumps({"cluster": "zz"}))
        session.put("cornerfarm/progress/worker/w0", '{"worker": "w0", "done": NaN}')
        session.put("cornerfarm/progress/summary", '{"campaign": "x", "games_done": 1e999}')
        time.sleep(0.5)


def test_the_page_shows_the_campaign_and_updates_when_a_game_is_folded(tmp_path: Path) -> None:
    port = free_port()
    rates = {"a1": {"F1": 0.30, "F2": 0.26}, "b1": {"F1": 0.22, "F2": 0.27}}
    campaign = write_campaign(
        tmp_path, port, duration_s=0.4, rates=rates, decision={"max_games": 400}
    )
    coordinator = start_coordinator(campaign, tmp_path)
    web_port = free_port()
    page = subprocess.Popen(
        [sys.executable, "-m", "cornerfarm.cli.main", "monitor", "--web", "--port",
         str(web_port), "--connect", f"tcp/127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    url = f"http://127.0.0.1:{web_port}/"
    driver = None
    worker = None
    try:
        assert "dashboard at" in (page.stdout.readline() if page.stdout else "")
        with urllib.request.urlopen(url + "state", timeout=10) as reply:
            assert b'"campaign": "farmtest"' in reply.read()
        driver = browser(tmp_path)
        driver.get(url)
        wait_for(
            lambda: (
                "campaign farmtest"
                in driver.execute_script("return document.getElementById('title').textContent")
            ),
            20,
            "the title",
        )
        worker = start_worker(port, tmp_path, "w0", "--slots", "1")

        def read(script: str):  # type: ignore[no-untyped-def]
            """Read the page in one step: it redraws itself on every update."""
            return driver.execute_script(script)

        def games_done() -> int:
            text = read("return document.getElementById('games-done')?.textContent || ''")
            return int(text) if text.isdigit() else -1

        wait_for(lambda: games_done() >= 1, 30, "a first folded game on the page")
        before = games_done()
        wait_for(lambda: games_done() > before, 30, "the page to update after a game")
        clusters = read(
            "return [...document.querySelectorAll('section.cluster')].map(s => s.dataset.cluster)"
        )
        assert sorted(clusters) == ["A", "B"]
        assert read("return document.querySelectorAll('section.cluster svg polyline').length") >= 4
        workers = read("return document.getElementById('worker-table').textContent")
        assert "w0" in workers and "set plays/min" in workers
        # the rates are the coordinator's: a page opened now shows them at once
        rate = "return [...document.querySelectorAll('#worker-table td')].map(t => t.textContent)"
        row = read(rate)
        assert row[row.index("w0") + 6] not in ("-", "")  # games/h
        strangers_publish(port)  # anyone on the bus may publish under the progress keys
        time.sleep(1.5)
        assert read("return document.title") != "PWNED"
        assert read("return document.querySelectorAll('main img').length") == 0
        assert "evil" not in read("return document.getElementById('worker-table').textContent")
        clusters = read(
            "return [...document.querySelectorAll('section.cluster')].map(s => s.dataset.cluster)"
        )
        assert sorted(clusters) == ["A", "B"]  # the page still draws
        with urllib.request.urlopen(url + "state", timeout=10) as reply:
            json.loads(reply.read(), parse_constant=refuse)  # strict JSON: no NaN
        if SCREENSHOT:  # once a pair is decided, for a picture with everything on it
            deadline = time.monotonic() + 60
            decided = "return document.querySelector('main').textContent.includes('>')"
            while time.monotonic() < deadline and not read(decided):
                time.sleep(0.5)
            time.sleep(1)
            driver.save_screenshot(SCREENSHOT)
        # the first view is complete without another request: the state is in the page
        with urllib.request.urlopen(url, timeout=10) as reply:
            assert b'"campaign": "farmtest"' in reply.read()
        # a headless browser with a virtual time budget finishes, and shows the data
        dumped = subprocess.run(
            [CHROMIUM, "--headless=new", "--no-sandbox", "--disable-gpu",
             f"--user-data-dir={tmp_path / 'dump'}", "--virtual-time-budget=5000",
             "--dump-dom", url],
            capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        assert "campaign farmtest" in dumped.stdout and "waiting for" not in dumped.stdout
        # the coordinator stops: within seconds the page says it is silent, and a page
        # opened now says so at once
        stop(coordinator)
        title = "return document.getElementById('title').textContent"
        wait_for(lambda: "coordinator silent for" in read(title), 10, "the silent notice")
        driver.get(url)
        assert "coordinator silent for" in read(title)
    finally:
        if driver is not None:
            driver.quit()
        if worker is not None:
            stop(worker)
        stop(coordinator)
        page.terminate()
        page.wait(timeout=20)


def test_the_page_shows_odd_and_refused_workers_with_their_evidence(tmp_path: Path) -> None:
    """The progress a coordinator publishes when a worker is flagged (and one refused),
    published here by the router the page's monitor joins; markup in a field stays text."""
    import threading

    from cornerfarm.common.bus import BusConfig, open_session

    port, web_port = free_port(), free_port()
    odd = {
        "worker": "w3", "cluster": "A", "formation": "F1", "opponent": "<b>a1</b>",
        "games": 33, "rate": 0.335, "others_rate": 0.236, "log_evidence": 11.2,
        "threshold": 10.3, "direction": "higher",
    }  # fmt: skip
    samples = {
        "cornerfarm/progress/summary": {"campaign": "farmtest", "finished": False,
                                        "games_done": 40, "odd_workers": ["w3"]},
        "cornerfarm/progress/worker/w3": {"worker": "w3", "alive": True, "done": 10, "odd": [odd]},
        "cornerfarm/progress/worker/w4": {"worker": "w4", "alive": True, "done": 1,
                                          "refused": "programs/F1: the campaign pins 'ab'"},
    }  # fmt: skip
    stop_event = threading.Event()
    router = open_session(BusConfig(mode="router", listen=(f"tcp/127.0.0.1:{port}",)))

    def publish() -> None:
        while not stop_event.is_set():
            for key, body in samples.items():
                router.put(key, json.dumps(body))
            stop_event.wait(0.3)

    publisher = threading.Thread(target=publish, daemon=True)
    publisher.start()
    page = subprocess.Popen(
        [sys.executable, "-m", "cornerfarm.cli.main", "monitor", "--web", "--port",
         str(web_port), "--connect", f"tcp/127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    driver = None
    try:
        assert "dashboard at" in (page.stdout.readline() if page.stdout else "")
        driver = browser(tmp_path)
        driver.get(f"http://127.0.0.1:{web_port}/")

        def table() -> str:
            return driver.execute_script(
                "return document.getElementById('worker-table').textContent"
            )

        wait_for(lambda: "odd on" in table(), 30, "the odd worker on the page")
        assert "odd on A/F1/<b>a1</b>: 0.335 vs 0.236 over 33 games" in table()
        assert "refused: programs/F1: the campaign pins 'ab'" in table()
        assert driver.execute_script("return document.querySelectorAll('main b').length") == 0
        shown = driver.execute_script("return document.getElementById('odd-workers').textContent")
        assert shown == "odd workers: w3"
    finally:
        stop_event.set()
        publisher.join()
        if driver is not None:
            driver.quit()
        page.terminate()
        page.wait(timeout=20)
        router.close()


def test_the_page_groups_clusters_by_set_play(tmp_path: Path) -> None:
    """The page of a campaign of several set plays: a heading per set play, in their
    order, each with its clusters (the page's server fed progress samples, no bus)."""
    import threading
    from http.server import ThreadingHTTPServer

    from cornerfarm.cli.web import LiveProgress, handler_for
    from cornerfarm.common.keys import Keys

    keys = Keys()
    progress = LiveProgress(keys)
    row = {"formation": "K1", "status": "active", "games": 3, "n": 60, "k": 9, "mean": 0.16,
           "hdi": [0.1, 0.2], "alpha": 11.0, "beta": 53.0}  # fmt: skip
    for key in ("kick_in:man", "free_kick:wall", "zonal", "kick_in:alpha"):
        progress.on_sample(keys.progress_cluster(key), {"cluster": key, "formations": [row]})
    progress.on_sample(keys.progress_summary, {"campaign": "strat", "clusters": 4})
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler_for(progress))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    driver = None
    try:
        driver = browser(tmp_path)
        driver.get(f"http://127.0.0.1:{server.server_address[1]}/")
        headings = driver.execute_script(
            "return [...document.querySelectorAll('h2.situation')].map(h => h.textContent)"
        )
        assert headings == ["corner kicks", "free kicks", "kick-ins"]
        titles = driver.execute_script(
            "return [...document.querySelectorAll('section.cluster h2')].map(h => h.textContent)"
        )
        assert [t.split(":")[0] for t in titles] == [
            "cluster zonal", "cluster wall", "cluster alpha", "cluster man",
        ]  # fmt: skip
    finally:
        if driver is not None:
            driver.quit()
        server.shutdown()
