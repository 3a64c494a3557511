"""Save a screenshot of the teleguide console on the simulated lab: docs/teleguide.png.

Starts ``morduc-server --scene lab`` and ``morduc-client teleguide`` on free ports, drives a
few steps with the keyboard in headless Chromium (selenium, Debian's chromium and
chromedriver) and saves the page. Run: ``.venv/bin/python tools/teleguide_screenshot.py``.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.keys import Keys

from server.process import SimulatedServer, free_port

REPO = Path(__file__).resolve().parent.parent
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


def _answers(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=2) as response:
            return bool(response.status == 200)
    except OSError:
        return False


def _wait_live(driver: webdriver.Chrome, timeout_s: float = 60.0) -> None:
    """Until the page says its view is live (its ``data-field="state"``)."""
    state = "return document.querySelector('[data-field=state]').dataset.value"
    deadline = time.monotonic() + timeout_s
    while driver.execute_script(state) != "live":
        if time.monotonic() > deadline:
            raise SystemExit("teleguide_screenshot: the page never went live")
        time.sleep(0.1)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "teleguide.png")
    parser.add_argument("--size", default="1280,800", help="window width,height")
    args = parser.parse_args()
    with SimulatedServer("lab") as robot:
        port = free_port("127.0.0.1")
        console = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "client.cli",
                "teleguide",
                "--url",
                robot.url,
                "--port",
                str(port),
            ]
        )
        try:
            url = f"http://127.0.0.1:{port}/"
            deadline = time.monotonic() + 60
            while not _answers(url):
                if console.poll() is not None or time.monotonic() > deadline:
                    print("teleguide_screenshot: the console did not start", file=sys.stderr)
                    return 1
                time.sleep(0.2)
            options = webdriver.ChromeOptions()
            for flag in (*FLAGS, f"--window-size={args.size}"):
                options.add_argument(flag)
            with tempfile.TemporaryDirectory() as profile:
                options.add_argument(f"--user-data-dir={profile}")
                driver = webdriver.Chrome(options=options, service=Service("/usr/bin/chromedriver"))
                try:
                    driver.get(url)
                    _wait_live(driver)
                    keys = [Keys.ARROW_UP] * 5 + [Keys.ARROW_LEFT]
                    for key in keys:
                        ActionChains(driver).send_keys(key).perform()
                        time.sleep(0.3)
                    time.sleep(1)
                    _wait_live(driver)
                    args.out.parent.mkdir(parents=True, exist_ok=True)
                    driver.save_screenshot(str(args.out))
                finally:
                    driver.quit()
        finally:
            console.send_signal(signal.SIGINT)
            console.wait(timeout=15)
    print(f"teleguide_screenshot: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
