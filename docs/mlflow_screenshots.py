"""Check the MLflow UI in a real headless browser and take the screenshots of docs/mlflow.md.

    python reproduce/table1.py --runs 2 --cycles 1000          # in an empty folder
    python docs/mlflow_screenshots.py --store sqlite:///mlflow.db --out docs/img

Starts ``mlflow server`` on the store (127.0.0.1, a free port), opens it in headless Chromium
through Selenium and the system's chromedriver (``pip install selenium``; no browser is
downloaded), checks what a user sees and writes three PNGs into ``--out``:

* ``mlflow_runs.png``: the experiment's runs, the parent run expanded to its nested runs;
* ``mlflow_reward_curves.png``: the chart view, the two growsnn seeds' ``reward_smoothed``;
* ``mlflow_artifacts.png``: a nested run's artifacts, the network drawing open.

Checks (exit 1 with one line if one fails): the experiment opens on its runs, not on the
GenAI overview, when the UI is in its "Model training" mode, which the address the scripts
print selects and which the browser then keeps; a nested run's metric charts are lines over
cycles, not bars; the reward chart of the chart view draws one line per seed.
"""

from __future__ import annotations

import argparse
import io
import json
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import quote

from reproduce.mlflow_server import ServerDidNotStart, local_server

CHROMIUM_FLAGS = (
    "--headless --no-sandbox --disable-gpu --disable-quic --no-first-run "
    "--disable-background-networking --disable-component-update --disable-sync"
).split()
MODEL_TRAINING = "workflowType=machine_learning"
MAX_PNG_BYTES = 200_000


@contextmanager
def mlflow_server(store: str) -> Iterator[str]:
    """``mlflow server`` on ``store`` at 127.0.0.1 on a free port: its URL; stopped after."""
    try:
        with local_server(store) as url:
            yield url
    except ServerDidNotStart as exc:
        raise SystemExit(str(exc)) from None


@contextmanager
def chromium(binary: str, driver: str) -> Iterator[object]:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = binary
    with tempfile.TemporaryDirectory() as profile:
        for flag in [*CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--window-size=1500,950"]:
            options.add_argument(flag)
        browser = webdriver.Chrome(service=Service(driver), options=options)
        try:
            yield browser
        finally:
            browser.quit()


def text_of(browser) -> str:
    return browser.find_element("tag name", "body").text


def wait_for(browser, *words: str, limit: float = 120) -> str:
    """The first of ``words`` the page shows within ``limit`` seconds (else exit 1)."""
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        body = text_of(browser)
        for w in words:
            if w in body:
                return w
        time.sleep(1)
    raise SystemExit(f"the page {browser.current_url} never showed any of {words}")


def check(ok: bool, message: str) -> None:
    if not ok:
        raise SystemExit(f"check failed: {message}")
    print(f"ok: {message}")


def expand(browser, run_name: str, child: str) -> None:
    """Show the nested runs of the parent run ``run_name`` in the runs table (its +/- button;
    the UI keeps that state, so only if ``child`` is not shown yet)."""
    from selenium.webdriver.common.by import By

    time.sleep(2)
    if child in text_of(browser):
        return
    name = browser.find_element(By.XPATH, f"//span[text()={json.dumps(run_name)}]")
    cell = name.find_element(By.XPATH, "./ancestor::*[@role='gridcell'][1]")
    cell.find_element(By.CSS_SELECTOR, "button").click()


def lines_and_bars(browser) -> tuple[int, int]:
    """Plotly traces on the page: (line traces, bar traces)."""
    from selenium.webdriver.common.by import By

    lines = len(browser.find_elements(By.CSS_SELECTOR, "g.trace.scatter path.js-line"))
    return lines, len(browser.find_elements(By.CSS_SELECTOR, "g.trace.bars"))


def save_png(browser, path: Path) -> None:
    """The window as a PNG of at most :data:`MAX_PNG_BYTES` (fewer colours if need be)."""
    from PIL import Image

    image = Image.open(io.BytesIO(browser.get_screenshot_as_png())).convert("RGB")
    for colours in (256, 128, 64):
        buf = io.BytesIO()
        image.quantize(colours).save(buf, "PNG", optimize=True)
        if buf.tell() <= MAX_PNG_BYTES:
            break
    path.write_bytes(buf.getvalue())
    print(f"wrote {path} ({buf.tell() // 1000} kB)")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--store", default="sqlite:///mlflow.db", help="the tracking store")
    parser.add_argument("--experiment", default="table1")
    parser.add_argument("--out", type=Path, default=Path("docs/img"))
    parser.add_argument("--chromium", default="/usr/bin/chromium")
    parser.add_argument("--chromedriver", default="/usr/bin/chromedriver")
    args = parser.parse_args(argv)
    from mlflow import MlflowClient

    args.out.mkdir(parents=True, exist_ok=True)
    with mlflow_server(args.store) as url, chromium(args.chromium, args.chromedriver) as b:
        client = MlflowClient(tracking_uri=url)
        exp = client.get_experiment_by_name(args.experiment)
        if exp is None:
            raise SystemExit(f"no experiment {args.experiment!r} in {args.store}")
        runs = client.search_runs([exp.experiment_id], order_by=["attributes.start_time DESC"])
        parent = next(r for r in runs if "mlflow.parentRunId" not in r.data.tags)
        seeds = sorted(
            (r for r in runs if r.data.tags.get("mlflow.parentRunId") == parent.info.run_id
             and r.data.tags.get("controller") == "growsnn"),
            key=lambda r: int(r.data.tags["seed"]),
        )  # fmt: skip
        home = f"{url}/#/experiments/{exp.experiment_id}"

        # a browser that never chose a mode: MLflow 3.18 opens the GenAI overview
        b.get(home)
        first = wait_for(b, parent.info.run_name, "first trace")
        print(f"without {MODEL_TRAINING}: {b.current_url.split('#')[1]} ({first!r} shown)")
        b.get(f"{home}/runs?{MODEL_TRAINING}")  # the address the scripts print
        wait_for(b, parent.info.run_name)
        check("first trace" not in text_of(b), "the printed address opens on the runs")
        b.get(home)  # the address's mode is not kept ...
        wait_for(b, "first trace")
        b.find_element("xpath", "//*[text()='Model training']").click()  # ... the sidebar's is
        wait_for(b, parent.info.run_name)
        b.execute_script("localStorage.setItem('mlflow.assistant.panelOpen_v1', 'false')")
        b.get(home)
        b.refresh()
        wait_for(b, parent.info.run_name, "first trace")
        check("/runs" in b.current_url, "after the sidebar's Model training, it opens on runs")
        expand(b, parent.info.run_name, seeds[0].info.run_name)
        wait_for(b, seeds[0].info.run_name)
        time.sleep(2)
        save_png(b, args.out / "mlflow_runs.png")

        growsnn = quote("tags.controller = 'growsnn'")
        b.get(f"{home}/runs?{MODEL_TRAINING}&searchFilter={growsnn}&compareRunsMode=CHART")
        wait_for(b, parent.info.run_name)
        expand(b, parent.info.run_name, seeds[0].info.run_name)
        wait_for(b, seeds[0].info.run_name)
        box = b.find_element("css selector", "input[placeholder='Search metric charts']")
        box.send_keys("reward_smoothed")
        time.sleep(6)
        lines, _ = lines_and_bars(b)
        check(lines >= len(seeds[:2]), f"the chart view draws {lines} reward curves")
        save_png(b, args.out / "mlflow_reward_curves.png")

        run = f"{home}/runs/{seeds[0].info.run_id}"
        b.get(f"{run}/model-metrics?{MODEL_TRAINING}")
        wait_for(b, seeds[0].info.run_name)
        time.sleep(20)  # the charts draw after the page's text
        lines, bars = lines_and_bars(b)
        check(lines > 0 and bars == 0, f"a nested run's charts: {lines} lines, {bars} bars")

        b.get(f"{run}/artifacts/network.png?{MODEL_TRAINING}")
        wait_for(b, "network.safetensors")
        time.sleep(4)
        save_png(b, args.out / "mlflow_artifacts.png")


if __name__ == "__main__":
    main()
