"""The teleguide console in a real browser (headless Chromium) against the simulated robot.

Skipped with one line where Chromium, chromedriver or selenium is missing.
"""

from __future__ import annotations

import http.server
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from server.process import SimulatedServer, free_port
from tests.conftest import load_module

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
if CHROMIUM is None or CHROMEDRIVER is None:
    pytest.skip(
        "chromium or chromedriver not found: apt-get install chromium chromium-driver",
        allow_module_level=True,
    )
webdriver = pytest.importorskip(
    "selenium.webdriver", reason="selenium not installed: make .venv/.installed (test extras)"
)
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.action_chains import ActionChains  # noqa: E402
from selenium.webdriver.common.keys import Keys  # noqa: E402

screenshot = load_module(Path(__file__).resolve().parents[2] / "tools" / "teleguide_screenshot.py")
BROWSER_FLAGS = (*screenshot.FLAGS, "--window-size=1400,1000")
"""The screenshot tool's headless flags, in a window tall enough for the whole page."""


def _get_json(url: str) -> Any:
    with urllib.request.urlopen(url, timeout=10) as response:
        return json.load(response)


def _wait(what: str, check: Callable[[], Any], timeout: float = 60.0) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = check()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


class ConsoleProcess:
    """``morduc-client teleguide`` in a child process."""

    def __init__(self, robot_url: str, log: Path) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}/"
        self.log = log
        command = [
            sys.executable,
            "-m",
            "client.cli",
            "teleguide",
            "--url",
            robot_url,
            "--port",
            str(self.port),
        ]
        with log.open("wb") as out:
            self.process = subprocess.Popen(
                command,
                stdout=out,
                stderr=subprocess.STDOUT,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
        _wait("the console to answer", self._answers, timeout=60)

    def _answers(self) -> bool:
        assert self.process.poll() is None, self.log.read_text()
        try:
            with urllib.request.urlopen(self.url, timeout=2) as response:
                return bool(response.status == 200)
        except OSError:
            return False

    def stop(self) -> str:
        """Ctrl-C the console; its output."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=5)
        return self.log.read_text()


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    options = webdriver.ChromeOptions()
    for flag in BROWSER_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}")
    options.binary_location = CHROMIUM
    driver = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
    driver.set_page_load_timeout(30)
    yield driver
    driver.quit()


def _start_robot_and_console(folder: Path, scene: str, *extra: str) -> tuple[Any, Any]:
    robot = SimulatedServer(scene, log_path=folder / "server.log", extra_args=extra)
    robot.start()
    try:
        return robot, ConsoleProcess(robot.url, folder / "console.log")
    except BaseException:
        robot.stop()
        raise


def _stop(robot: SimulatedServer, console: ConsoleProcess, outputs: list[str]) -> None:
    outputs.append(console.stop())
    robot.stop()


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """The lab and the corridor (90 degree turns), each with a console, started side by side."""
    scenes = {"lab": (), "corridor": ("--step-deg", "90")}
    started: dict[str, Any] = {}
    errors: list[BaseException] = []

    def start(scene: str) -> None:
        try:
            started[scene] = _start_robot_and_console(
                tmp_path_factory.mktemp(scene), scene, *scenes[scene]
            )
        except BaseException as err:
            errors.append(err)

    threads = [threading.Thread(target=start, args=(scene,)) for scene in scenes]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    outputs: list[str] = []
    try:
        if errors:
            raise errors[0]
        yield started
    finally:
        stoppers = [
            threading.Thread(target=_stop, args=(*pair, outputs)) for pair in started.values()
        ]
        for thread in stoppers:
            thread.start()
        for thread in stoppers:
            thread.join()
    for output in outputs:  # the console printed lines, never a traceback
        assert "Traceback" not in output, output


@pytest.fixture
def lab(simulated: dict[str, Any]) -> tuple[SimulatedServer, ConsoleProcess]:
    return simulated["lab"]  # type: ignore[no-any-return]


@pytest.fixture
def corridor(simulated: dict[str, Any]) -> tuple[SimulatedServer, ConsoleProcess]:
    return simulated["corridor"]  # type: ignore[no-any-return]


def _open(browser: Any, console: ConsoleProcess) -> None:
    browser.get(console.url)

    def live() -> bool:
        return bool(_text(browser, "t-tick").isdigit())

    _wait("a live frame", live)


def _text(browser: Any, element_id: str) -> str:
    return str(browser.find_element("id", element_id).text)


def _page_x(browser: Any) -> float:
    return float(_text(browser, "t-pose").split(",")[0])


def _robot_x(robot: SimulatedServer) -> float:
    return float(_get_json(robot.url + "/status.json")["robot"]["odometry"]["x_mm"])


def _console_state(console: ConsoleProcess, token: str) -> Any:
    request = urllib.request.Request(
        console.url + "api/state", headers={"X-Teleguide-Token": token}
    )
    with urllib.request.urlopen(request, timeout=10) as response:
        return json.load(response)


def _press(browser: Any, key: str, times: int = 1) -> None:
    actions = ActionChains(browser)
    for _ in range(times):
        actions.send_keys(key)
    actions.perform()


def test_arrow_up_three_times_drives_300_mm_and_2_switches_to_lines(
    browser: Any, lab: tuple[SimulatedServer, ConsoleProcess], tmp_path: Path
) -> None:
    robot, console = lab
    _open(browser, console)
    start_robot, start_page = _robot_x(robot), _page_x(browser)
    _press(browser, Keys.ARROW_UP, 3)
    _wait("three steps on the robot", lambda: _robot_x(robot) - start_robot > 250)
    time.sleep(0.5)  # no fourth step comes
    moved_robot = _robot_x(robot) - start_robot
    _wait("the pose on the page", lambda: abs(_page_x(browser) - start_page - moved_robot) <= 2)
    moved_page = _page_x(browser) - start_page
    assert moved_robot == pytest.approx(300, abs=30)
    assert moved_page == pytest.approx(moved_robot, abs=2)
    assert "(key ArrowUp)" in _text(browser, "t-motion")

    _press(browser, "2")
    frame = browser.find_element("id", "frame")
    _wait("a frame in lines mode", lambda: frame.get_attribute("data-mode") == "lines")
    ticks: set[str] = set()

    def five_frames_in_lines_mode() -> bool:  # the following frames stay in lines mode
        ticks.add(_text(browser, "t-tick"))
        assert frame.get_attribute("data-mode") == "lines"
        return len(ticks) >= 5

    _wait("five more frames", five_frames_in_lines_mode)
    assert "mode lines" in _text(browser, "mode")
    browser.save_screenshot(str(tmp_path / "console.png"))
    assert (tmp_path / "console.png").stat().st_size > 10_000


def test_driving_at_a_wall_shows_the_refusal_banner(
    browser: Any, corridor: tuple[SimulatedServer, ConsoleProcess]
) -> None:
    robot, console = corridor
    _open(browser, console)
    _press(browser, Keys.ARROW_LEFT, 2)  # two 90 degree turns: facing the west wall, 1 m away
    _wait("the turn", lambda: abs(float(_text(browser, "t-theta").rstrip("°"))) > 170)
    body = browser.find_element("tag name", "body")
    ActionChains(browser).key_down(Keys.ARROW_UP, body).perform()  # held: repeats
    try:
        banner = browser.find_element("id", "banner")
        _wait("the refusal banner", banner.is_displayed, timeout=30)
    finally:
        ActionChains(browser).key_up(Keys.ARROW_UP, body).perform()
    assert banner.text.startswith("refused: obstacle")
    assert banner.text.endswith("mm ahead")
    assert _get_json(robot.url + "/status.json")["http"]["moves_refused"] >= 1


class _ForeignPage(http.server.BaseHTTPRequestHandler):
    """Another web site: its page posts a move to the console with a stolen page token."""

    body = b""

    def do_GET(self) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.end_headers()
        self.wfile.write(self.body)

    def log_message(self, *args: Any) -> None:
        pass


def test_a_page_from_another_origin_cannot_move_the_robot(
    browser: Any, lab: tuple[SimulatedServer, ConsoleProcess]
) -> None:
    robot, console = lab
    _open(browser, console)
    token = browser.execute_script(
        "return document.querySelector('meta[name=\"teleguide-token\"]').content"
    )
    target = f"{console.url}api/control?token={token}"
    page = f"""<!doctype html><title>foreign</title><script>
    fetch({json.dumps(target)}, {{method: 'POST', mode: 'no-cors',
      body: JSON.stringify({{control: 'fow', cause: 'foreign'}})}})
      .then(() => {{ document.title = 'posted'; }}, () => {{ document.title = 'failed'; }});
    </script>"""
    handler = type("Handler", (_ForeignPage,), {"body": page.encode()})
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        before = _robot_x(robot)
        refused = _console_state(console, token)["refused_requests"]
        browser.get(f"http://127.0.0.1:{server.server_address[1]}/")
        _wait("the foreign page's post", lambda: browser.title in ("posted", "failed"))
        time.sleep(0.5)
        assert _robot_x(robot) == before
        assert _console_state(console, token)["refused_requests"] == refused + 1
    finally:
        server.shutdown()
        server.server_close()
    _open(browser, console)  # and the console's own page still drives
    assert _robot_x(robot) == before
