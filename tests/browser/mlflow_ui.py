"""The MLflow UI checked in a real browser: a sweep's trials nested under its parent run, with
the figures of merit, in headless Chromium.

    python tests/browser/mlflow_ui.py --store sqlite:///mlflow.db --screenshot ui.png

Starts ``mlflow server`` on a free loopback port over the store, opens the experiment's runs
page (MLflow's *model training* view), expands the newest sweep's parent run, adds the
columns of the four figures of merit and checks that every child run of that sweep is shown
under it with them; saves a screenshot. Exit status 0 when the page shows all of it, 1 with
what is missing otherwise.

Needs Chromium (Debian: ``apt-get install chromium``) and Playwright's Python package
(``pip install playwright``; its own browser download is not needed, the system Chromium is
used). Not part of the test suite, which checks what the UI reads through the same server's
REST API (``tests/test_mlflow.py``).
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from mlflow import MlflowClient

FIGURES_OF_MERIT = (
    "u_relative_mean_l2",
    "max_real_eigenvalue",
    "worst_final_norm",
    "mean_percent_extra_cost",
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(store: str, port: int, timeout: float = 180.0) -> subprocess.Popen:
    """``mlflow server`` over ``store`` on ``127.0.0.1:port``, once it answers."""
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
    server = subprocess.Popen(
        [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", store,
         "--host", "127.0.0.1", "--port", str(port), "--workers", "1"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=5) as r:
                if r.status == 200:
                    return server
        except OSError:
            time.sleep(1.0)
    server.terminate()
    raise RuntimeError(f"mlflow server did not answer on port {port} in {timeout:.0f} s")


def check(store: str, experiment: str, screenshot: Path, chromium: str) -> list[str]:
    """What the runs page fails to show (empty: all of it)."""
    from playwright.sync_api import sync_playwright

    client = MlflowClient(store)
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        return [f"no experiment {experiment!r} in {store}"]
    sweeps = client.search_runs(
        [exp.experiment_id], "tags.`qrlab.kind` = 'sweep'", order_by=["start_time DESC"]
    )
    if not sweeps:
        return [f"no sweep run in experiment {experiment!r}"]
    parent = sweeps[0]
    children = client.search_runs(
        [exp.experiment_id], f"tags.`mlflow.parentRunId` = '{parent.info.run_id}'"
    )
    port = free_port()
    server = start_server(store, port)
    missing = []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
            viewport = {"width": 2200, "height": 320 + 46 * len(children)}
            page = browser.new_page(viewport=viewport)
            url = f"http://127.0.0.1:{port}/#/experiments/{exp.experiment_id}"
            page.goto(f"{url}?workflowType=machine_learning")
            page.get_by_text(parent.info.run_name, exact=True).wait_for(timeout=60_000)
            close = page.get_by_role("button", name="Close")
            if close.count():
                close.first.click()  # the assistant's side panel
            headers = page.locator("[role=columnheader]")
            for metric in FIGURES_OF_MERIT:
                if metric not in headers.all_inner_texts():
                    page.get_by_role("button", name="Columns").click()
                    page.get_by_text(metric, exact=True).first.click()
                    page.keyboard.press("Escape")
            row = page.locator("[role=row]", has_text=parent.info.run_name).first
            row.locator("button[data-component-id*='runnamecellrenderer']").first.click()
            for child in children:
                try:
                    page.get_by_text(child.info.run_name, exact=True).wait_for(timeout=30_000)
                except Exception:
                    missing.append(f"child run {child.info.run_name} not shown")
            shown = set(headers.all_inner_texts())
            missing += [f"column {m} not shown" for m in FIGURES_OF_MERIT if m not in shown]
            page.screenshot(path=str(screenshot))
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=30)
    if not children:
        missing.append(f"sweep {parent.info.run_name} has no child runs")
    return missing


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--store", default="sqlite:///mlflow.db")
    parser.add_argument("--experiment", default="qrlab")
    parser.add_argument("--screenshot", type=Path, default=Path("mlflow_ui.png"))
    parser.add_argument("--chromium", default="/usr/bin/chromium")
    args = parser.parse_args()
    missing = check(args.store, args.experiment, args.screenshot, args.chromium)
    for line in missing:
        print(f"MISSING: {line}")
    print(f"screenshot: {args.screenshot}")
    sys.exit(1 if missing else 0)


if __name__ == "__main__":
    main()
