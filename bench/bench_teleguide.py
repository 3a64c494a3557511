"""Key press to displayed frame in the teleguide console, in a real browser (headless Chromium).

The simulated server (lab, 640x480 per eye, 30 Hz camera) and ``morduc-client teleguide``
run as subprocesses on loopback; the page is the console's own in Chromium (selenium). For
each press of a key (ArrowUp/ArrowDown steps, ArrowLeft/ArrowRight turns, each followed by
its opposite so the robot stays in open space) the page times, from the keydown event to
the animation frame that draws the first frame with the new pose (its ``teleguide:frame``
event, dispatched as the frame is drawn). Measured for the left eye and for both eyes.

Baselines, same run: the robot's own answer to a move (``GET /datilaserandimg.fow.jpg`` from
this process before the page opens: the step plus the first camera frame after it), and the
same answer as the console saw it for each press while the page watched (under the load of
the camera, the fusion and the browser): what the console adds beyond it is the fusion, two
local hops and the browser's decode. Target: p50 <= 45 ms and p95 <= 70 ms.
Writes ``bench/results/bench_teleguide.json``.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from typing import Any

from _load import REPO, free_port, start, stop
from _results import write
from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.keys import Keys

TARGET_P50_MS = 45.0
TARGET_P95_MS = 70.0
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1400,1000",
)
TIMER = """
window.__presses = [];
window.__pending = null;
document.addEventListener('keydown', (event) => {
  const pose = (name) => Number(document.querySelector(`[data-field="${name}"]`).dataset.value);
  window.__pending = {key: event.key, at: performance.now(),
                      x: pose('x_mm'), theta: pose('theta_deg')};
}, true);
window.addEventListener('teleguide:frame', (event) => {
  const pending = window.__pending;
  const odometry = event.detail && event.detail.odometry;
  if (!pending || !odometry) return;
  const moved = Math.abs(odometry.x_mm - pending.x) > 1
    || Math.abs(odometry.theta_deg - pending.theta) > 0.5;
  if (!moved) return;
  window.__pending = null;  // drawn in this animation frame: painted as it ends
  window.__presses.push({key: pending.key, ms: performance.now() - pending.at});
});
"""
PAIRS = {"moves": (Keys.ARROW_UP, Keys.ARROW_DOWN), "turns": (Keys.ARROW_LEFT, Keys.ARROW_RIGHT)}


def percentile(values: list[float], share: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(share * (len(ordered) - 1)))]


def robot_round_trips(robot_url: str, count: int) -> list[float]:
    """The robot's own answer to a move, ms (fow then bak, a pause between)."""
    times = []
    for index in range(count):
        move = "fow" if index % 2 == 0 else "bak"
        started = time.perf_counter()
        with urllib.request.urlopen(f"{robot_url}/datilaserandimg.{move}.jpg") as response:
            response.read()
        times.append((time.perf_counter() - started) * 1000.0)
        time.sleep(0.25)
    return times


ROUND_TRIP = "return document.querySelector('[data-field=round_trip_ms]').dataset.value"


def measure(browser: Any, presses: int) -> dict[str, tuple[list[float], list[float]]]:
    """For moves and turns on the page as it is: key press to displayed frame (ms), and the
    robot's answer to each move as the console saw it (ms, under the same load)."""
    results: dict[str, tuple[list[float], list[float]]] = {}
    for kind, keys in PAIRS.items():
        times: list[float] = []
        robot: list[float] = []
        for index in range(presses):
            browser.execute_script("window.__presses = [];")
            ActionChains(browser).send_keys(keys[index % 2]).perform()
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline:
                seen = browser.execute_script("return window.__presses;")
                if seen:
                    times.append(float(seen[0]["ms"]))
                    robot.append(float(browser.execute_script(ROUND_TRIP) or "nan"))
                    break
                time.sleep(0.02)
            time.sleep(0.3)  # within the robot's move rate; the next press from rest
        results[kind] = (times, [ms for ms in robot if math.isfinite(ms)])
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--presses", type=int, default=30, help="presses per kind and eye")
    args = parser.parse_args()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver_path = shutil.which("chromedriver")
    if chromium is None or driver_path is None:
        print("bench_teleguide: chromium and chromedriver are needed", file=sys.stderr)
        return 2
    robot_port, console_port = free_port(), free_port()
    robot = start(["-m", "server.cli", "--port", str(robot_port), "--scene", "lab"], robot_port)
    robot_url = f"http://127.0.0.1:{robot_port}"
    console = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "client.cli",
            "teleguide",
            "--url",
            robot_url,
            "--port",
            str(console_port),
        ],
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    console_url = f"http://127.0.0.1:{console_port}/"
    options = webdriver.ChromeOptions()
    for flag in FLAGS:
        options.add_argument(flag)
    profile = tempfile.mkdtemp(prefix="bench-teleguide-")
    options.add_argument(f"--user-data-dir={profile}")
    options.binary_location = chromium
    browser = None
    try:
        baseline = robot_round_trips(robot_url, 2 * args.presses)
        browser = webdriver.Chrome(options=options, service=Service(driver_path))
        deadline = time.monotonic() + 60
        while True:
            try:
                browser.get(console_url)
                break
            except Exception:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        state = "return document.querySelector('[data-field=state]').dataset.value"
        while browser.execute_script(state) != "live":
            time.sleep(0.1)
        browser.execute_script(TIMER)
        figures: dict[str, object] = {}
        everything: list[float] = []
        answers: list[float] = []
        for eye, presses_of_e in (("left", 0), ("both", 2)):
            for _ in range(presses_of_e):
                ActionChains(browser).send_keys("e").perform()
                time.sleep(0.5)
            shown = "return document.getElementById('frame').dataset.eye"
            while browser.execute_script(shown) != eye:
                time.sleep(0.1)
            time.sleep(1.0)
            for kind, (times, robot_ms) in measure(browser, args.presses).items():
                answers += robot_ms
                figures[f"{kind}_{eye}_p50_ms"] = round(statistics.median(times), 1)
                figures[f"{kind}_{eye}_p95_ms"] = round(percentile(times, 0.95), 1)
                figures[f"{kind}_{eye}_n"] = len(times)
                everything += times
                print(
                    f"{kind:5} {eye:4}: p50 {statistics.median(times):5.1f} ms, "
                    f"p95 {percentile(times, 0.95):5.1f} ms ({len(times)} presses)"
                )
    finally:
        if browser is not None:
            browser.quit()
        console.send_signal(signal.SIGINT)
        console.wait(15)
        stop(robot)
        shutil.rmtree(profile, ignore_errors=True)
    p50, p95 = statistics.median(everything), percentile(everything, 0.95)
    robot_p50 = statistics.median(baseline)
    loaded_p50 = statistics.median(answers) if answers else float("nan")
    met = p50 <= TARGET_P50_MS and p95 <= TARGET_P95_MS
    print(
        f"all: p50 {p50:.1f} ms, p95 {p95:.1f} ms; target p50 <= 45, p95 <= 70: "
        f"{'met' if met else 'missed'}"
    )
    print(
        f"baseline: the robot's own answer to a move, p50 {robot_p50:.1f} ms "
        f"(ratio {p50 / robot_p50:.2f}); while the page watched, as the console saw it, "
        f"p50 {loaded_p50:.1f} ms (ratio {p50 / loaded_p50:.2f})"
    )
    load = os.getloadavg()
    write(
        "bench_teleguide",
        figure=f"key to displayed frame p50 {p50:.1f} ms, p95 {p95:.1f} ms",
        baseline=f"the robot's answer to a move p50 {robot_p50:.1f} ms (ratio "
        f"{p50 / robot_p50:.2f}); {loaded_p50:.1f} ms while the page watched (ratio "
        f"{p50 / loaded_p50:.2f})",
        target="p50 <= 45 ms, p95 <= 70 ms",
        met=met,
        figures={
            **figures,
            "p50_ms": round(p50, 1),
            "p95_ms": round(p95, 1),
            "load_average_1min": round(load[0], 2),
        },
        baselines={
            "robot_move_p50_ms": round(robot_p50, 1),
            "robot_move_p95_ms": round(percentile(baseline, 0.95), 1),
            "robot_move_while_watched_p50_ms": round(loaded_p50, 1),
        },
        notes="moves and turns, left eye and both eyes; headless Chromium on loopback",
    )
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
