"""The teleguide console in a real browser (headless Chromium) against the simulated robot.

The page is read through its ``data-field`` attributes (frames.jsonl keys) and the robot
through its ``/status.json``. Skipped with one line where Chromium, chromedriver or selenium
is missing.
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
TOKEN = "s3cret-move-token"


def get_json(url: str) -> Any:
    with urllib.request.urlopen(url, timeout=10) as response:
        return json.load(response)


def wait_for(what: str, check: Callable[[], Any], timeout: float = 60.0) -> Any:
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

    def __init__(self, robot_url: str, log: Path, *extra: str) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}/"
        self.log = log
        command = [sys.executable, "-m", "client.cli", "teleguide", "--url", robot_url]
        command += ["--port", str(self.port), *extra]
        with log.open("wb") as out:
            self.process = subprocess.Popen(
                command,
                stdout=out,
                stderr=subprocess.STDOUT,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
        wait_for("the console to answer", self._answers, timeout=60)

    def _answers(self) -> bool:
        assert self.process.poll() is None, self.log.read_text()
        try:  # not the page itself: each load of it takes a page's place
            with urllib.request.urlopen(self.url + "static/teleguide.css", timeout=2) as response:
                return bool(response.status == 200)
        except OSError:
            return False

    def cpu_s(self) -> float:
        """User + system CPU seconds the console has used."""
        fields = Path(f"/proc/{self.process.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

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


class Page:
    """The console's page in the browser, read by its ``data-field`` values."""

    def __init__(self, browser: Any, console: ConsoleProcess) -> None:
        self.browser = browser
        self.console = console

    def open(self) -> Page:
        self.browser.get(self.console.url)
        self.wait_live()
        return self

    def value(self, name: str) -> str:
        script = "return document.querySelector(`[data-field='${arguments[0]}']`).dataset.value"
        return str(self.browser.execute_script(script, name))

    def text(self, name: str) -> str:
        script = "return document.querySelector(`[data-field='${arguments[0]}']`).textContent"
        return str(self.browser.execute_script(script, name))

    def number(self, name: str) -> float:
        return float(self.value(name))

    def field(self, name: str) -> tuple[str, str]:
        """A field's value and text, read at once (the page updates them with each frame)."""
        script = (
            "const e = document.querySelector(`[data-field='${arguments[0]}']`);"
            "return [e.dataset.value, e.textContent];"
        )
        value, text = self.browser.execute_script(script, name)
        return str(value), str(text)

    def state(self) -> str:
        return self.value("state")

    def wait_live(self, timeout: float = 60.0) -> None:
        wait_for(
            "a live view", lambda: self.state() == "live" and self.value("tick_count_ms"), timeout
        )

    def by_id(self, element_id: str) -> Any:
        return self.browser.find_element("id", element_id)

    def press(self, key: str, times: int = 1) -> None:
        actions = ActionChains(self.browser)
        for _ in range(times):
            actions.send_keys(key)
        actions.perform()

    def console_state(self) -> Any:
        """``/api/state`` as the page itself asks for it."""
        return self.browser.execute_async_script(
            """const done = arguments[arguments.length - 1];
            const token = document.querySelector('meta[name="teleguide-token"]').content;
            fetch('/api/state', {headers: {'X-Teleguide-Token': token}})
              .then((r) => r.json()).then(done, (e) => done(String(e)));"""
        )


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    options = webdriver.ChromeOptions()
    for flag in BROWSER_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}")
    options.binary_location = CHROMIUM
    driver = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
    driver.set_page_load_timeout(30)
    driver.set_script_timeout(30)
    yield driver
    driver.quit()


def _start(
    folder: Path, scene: str, robot_args: tuple[str, ...], console_args: tuple[str, ...]
) -> tuple[SimulatedServer, ConsoleProcess]:
    robot = SimulatedServer(scene, log_path=folder / "server.log", extra_args=robot_args)
    robot.start()
    try:
        return robot, ConsoleProcess(robot.url, folder / "console.log", *console_args)
    except BaseException:
        robot.stop()
        raise


SETUPS: dict[str, tuple[str, tuple[str, ...], tuple[str, ...]]] = {
    "lab": ("lab", ("--move-token", TOKEN), ("--token", TOKEN)),
    "corridor": ("corridor", ("--step-deg", "90"), ()),
    "spare": ("lab", (), ()),
}
"""The robots and consoles of this module: started side by side, each with its own flags."""


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    started: dict[str, Any] = {}
    errors: list[BaseException] = []

    def start(name: str) -> None:
        scene, robot_args, console_args = SETUPS[name]
        try:
            started[name] = _start(tmp_path_factory.mktemp(name), scene, robot_args, console_args)
        except BaseException as err:
            errors.append(err)

    threads = [threading.Thread(target=start, args=(name,)) for name in SETUPS]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    outputs: list[str] = []

    def stop(robot: SimulatedServer, console: ConsoleProcess) -> None:
        outputs.append(console.stop())
        robot.stop()

    try:
        if errors:
            raise errors[0]
        yield started
    finally:
        stoppers = [threading.Thread(target=stop, args=pair) for pair in started.values()]
        for thread in stoppers:
            thread.start()
        for thread in stoppers:
            thread.join()
    for output in outputs:  # the console printed lines, never a traceback
        assert "Traceback" not in output, output


def _robot(robot: SimulatedServer) -> Any:
    return get_json(robot.url + "/status.json")


def _robot_x(robot: SimulatedServer) -> float:
    return float(_robot(robot)["robot"]["odometry"]["x_mm"])


def test_arrow_up_three_times_drives_300_mm_and_2_switches_to_lines_and_the_form(
    browser: Any, simulated: dict[str, Any], tmp_path: Path
) -> None:
    robot, console = simulated["lab"]
    page = Page(browser, console).open()
    start_robot, start_page = _robot_x(robot), page.number("x_mm")
    page.press(Keys.ARROW_UP, 3)
    wait_for("three steps on the robot", lambda: _robot_x(robot) - start_robot > 250)
    time.sleep(0.5)  # no fourth step comes
    moved_robot = _robot_x(robot) - start_robot
    wait_for(
        "the pose on the page", lambda: abs(page.number("x_mm") - start_page - moved_robot) <= 2
    )
    assert moved_robot == pytest.approx(300, abs=30)
    assert page.text("motion") == "fow: ok (key ArrowUp)"
    assert page.value("motion") == "ok"

    page.press("2")
    frame = page.by_id("frame")
    wait_for("a frame in lines mode", lambda: frame.get_attribute("data-mode") == "lines")
    ticks: set[str] = set()

    def five_frames_in_lines_mode() -> bool:  # the following frames stay in lines mode
        ticks.add(page.value("tick_count_ms"))
        assert frame.get_attribute("data-mode") == "lines"
        return len(ticks) >= 5

    wait_for("five more frames", five_frames_in_lines_mode)
    mode = browser.find_element("css selector", "[name='fusion.mode']")
    wait_for("the form to follow the key", lambda: mode.get_attribute("value") == "lines")
    page.press("1")
    wait_for("the form back", lambda: mode.get_attribute("value") == "colors+lines")
    browser.save_screenshot(str(tmp_path / "console.png"))
    assert (tmp_path / "console.png").stat().st_size > 10_000


def test_keys_drive_until_a_field_is_clicked_and_again_after_escape_or_the_image(
    browser: Any, simulated: dict[str, Any]
) -> None:
    robot, console = simulated["lab"]
    page = Page(browser, console).open()
    keys = page.by_id("keys")
    assert keys.get_attribute("data-state") == "drive"
    repeat = browser.find_element("css selector", "[name='repeat_hz']")
    repeat.click()
    assert keys.get_attribute("data-state") == "edit"
    assert "Esc" in keys.text
    before = _robot_x(robot)
    page.press(Keys.ARROW_UP)  # edits the number field, moves nothing
    time.sleep(0.6)
    assert _robot_x(robot) == before
    page.press(Keys.ESCAPE)
    wait_for("keys driving again", lambda: keys.get_attribute("data-state") == "drive")
    repeat.click()
    ActionChains(browser).move_to_element(page.by_id("view")).click().perform()
    wait_for("a click on the image", lambda: keys.get_attribute("data-state") == "drive")
    page.press(Keys.ARROW_UP)
    wait_for("the step", lambda: _robot_x(robot) > before + 50)


def test_a_refused_token_is_a_banner_in_operator_words(
    browser: Any, simulated: dict[str, Any]
) -> None:
    robot, console = simulated["lab"]
    page = Page(browser, console).open()
    token = browser.find_element("css selector", "[name='token']")
    token.send_keys("not-the-token")
    browser.find_element("id", "apply").click()
    wait_for(
        "the wrong token applied", lambda: "applied token" in page.by_id("options-result").text
    )
    page.by_id("view").click()
    before = _robot_x(robot)
    page.press(Keys.ARROW_UP)
    banner = page.by_id("banner")
    wait_for("the banner", banner.is_displayed, timeout=20)
    assert banner.text == "not moved: the robot wants its move token: give it under Network, token"
    assert _robot_x(robot) == before
    token = browser.find_element("css selector", "[name='token']")
    token.send_keys(TOKEN)
    browser.find_element("id", "apply").click()
    wait_for("the token applied", lambda: "applied token" in page.by_id("options-result").text)


@pytest.mark.parametrize("size", [(1280, 720), (1920, 1080)])
def test_the_image_and_the_drive_pad_fit_the_window_and_the_form_is_readable(
    browser: Any, simulated: dict[str, Any], size: tuple[int, int]
) -> None:
    _, console = simulated["spare"]
    browser.set_window_size(*size)
    try:
        page = Page(browser, console).open()
        frame = page.by_id("frame")
        for eye in ("left", "right", "both", "anaglyph", "side-by-side"):  # E's cycle
            wait_for(f"eye {eye}", lambda eye=eye: frame.get_attribute("data-eye") == eye)
            time.sleep(0.3)  # the layout follows the frame
            box = browser.execute_script(
                """const rect = (id) => document.getElementById(id).getBoundingClientRect();
                return {w: innerWidth, h: innerHeight, scroll: document.documentElement.scrollWidth,
                        stage: rect('stage'), pad: rect('pad'), gauge: rect('gauge'),
                        inputs: Array.from(document.querySelectorAll('#option-fields input'))
                          .map((i) => i.getBoundingClientRect().width)};"""
            )
            assert box["scroll"] <= box["w"]  # nothing sideways out of the window
            for part in ("stage", "pad", "gauge"):
                rect = box[part]
                assert rect["top"] >= 0 and rect["bottom"] <= box["h"] + 1, (eye, part, box)
                assert rect["right"] <= box["w"] + 1, (eye, part, box)
            assert box["stage"]["width"] >= 0.45 * box["w"], (eye, box)  # the room it has
            assert min(box["inputs"]) >= 150  # every option's value readable, not a few letters
            page.press("e")
        wait_for("eye left again", lambda: frame.get_attribute("data-eye") == "left")
    finally:
        browser.set_window_size(1400, 1000)


def test_driving_at_a_wall_shows_the_refusal_banner_with_the_clearance(
    browser: Any, simulated: dict[str, Any]
) -> None:
    robot, console = simulated["corridor"]
    page = Page(browser, console).open()
    page.press(Keys.ARROW_LEFT, 2)  # two 90 degree turns: facing the west wall, 1 m away
    wait_for("the turn", lambda: abs(page.number("theta_deg")) > 170)
    body = browser.find_element("tag name", "body")
    ActionChains(browser).key_down(Keys.ARROW_UP, body).perform()  # held: repeats
    try:
        banner = page.by_id("banner")
        wait_for("the refusal banner", banner.is_displayed, timeout=30)
    finally:
        ActionChains(browser).key_up(Keys.ARROW_UP, body).perform()
    assert banner.text.startswith("refused: obstacle ")
    assert " mm from the hull" in banner.text
    assert _robot(robot)["http"]["moves_refused"] >= 1
    value, text = page.field("clearance_mm")
    assert 0 <= float(value) <= 400  # the wall, from the hull
    assert text.startswith(f"{round(float(value))} mm from the hull, ")
    rows = browser.execute_script(  # read at once: the list is rebuilt with every frame
        "return Array.from(document.querySelectorAll('#obstacles li'), (li) => li.textContent)"
    )
    assert rows and "mm from the hull" in rows[0] and "laser" in rows[0], rows


class _ForeignPage(http.server.BaseHTTPRequestHandler):
    """Another web site: its page loads the console's page 100 times (to evict its token),
    then posts a move with a stolen page token."""

    body = b""

    def do_GET(self) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.end_headers()
        self.wfile.write(self.body)

    def log_message(self, *args: Any) -> None:
        pass


def test_another_site_can_neither_move_the_robot_nor_log_the_page_out(
    browser: Any, simulated: dict[str, Any]
) -> None:
    robot, console = simulated["lab"]
    page = Page(browser, console).open()
    token = browser.execute_script(
        "return document.querySelector('meta[name=\"teleguide-token\"]').content"
    )
    target = f"{console.url}api/control?token={token}"
    foreign = f"""<!doctype html><title>foreign</title><script>
    (async () => {{
      for (let i = 0; i < 100; i += 1) {{
        await fetch({json.dumps(console.url)}, {{mode: 'no-cors', credentials: 'include'}})
          .catch(() => null);
      }}
      await fetch({json.dumps(target)}, {{method: 'POST', mode: 'no-cors', credentials: 'include',
        body: JSON.stringify({{control: 'fow', cause: 'foreign'}})}}).catch(() => null);
      document.title = 'done';
    }})();
    </script>"""
    handler = type("Handler", (_ForeignPage,), {"body": foreign.encode()})
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        before = _robot_x(robot)
        refused = page.console_state()["refused_requests"]
        browser.switch_to.new_window("tab")
        browser.get(f"http://localhost:{server.server_address[1]}/")  # another site
        wait_for("the foreign page's loads and post", lambda: browser.title == "done")
        time.sleep(0.5)
        browser.close()
        browser.switch_to.window(browser.window_handles[0])
        assert _robot_x(robot) == before
        assert page.console_state()["refused_requests"] >= refused + 101
    finally:
        server.shutdown()
        server.server_close()
    page.by_id("view").click()
    page.press(Keys.ARROW_UP)  # the console's own page kept its token: it still drives
    wait_for("the step", lambda: _robot_x(robot) > before + 50)


def test_with_one_page_one_request_per_camera_frame(
    browser: Any, simulated: dict[str, Any]
) -> None:
    robot, console = simulated["spare"]
    Page(browser, console).open()
    time.sleep(1.0)
    first = _robot(robot)
    time.sleep(5.0)
    last = _robot(robot)
    frames = last["robot"]["counters"]["frames"] - first["robot"]["counters"]["frames"]
    replies = last["http"]["replies"] - first["http"]["replies"]
    assert frames >= 20  # the camera runs for the page
    assert replies / frames <= 1.1, (replies, frames)  # not two polls per frame


def test_the_footprint_s_colour_is_the_move_s_verdict_and_warns_before_the_wall(
    browser: Any, simulated: dict[str, Any]
) -> None:
    """Facing the corridor's wall (the refusal test left it so): back off, then step toward
    it; at each step the footprint's colour is what the step then answers, and it turns
    amber before the first refusal."""
    robot, console = simulated["corridor"]
    page = Page(browser, console).open()
    overlay = page.by_id("overlay")
    if not _has_safety(robot):  # a server before issue 31's /safety.json: no verdict to show
        wait_for("no verdict", lambda: overlay.get_attribute("data-verdict") == "unknown")
        assert "no verdict before the move" in page.by_id("gauge-text").text
        return
    page.press(Keys.ARROW_DOWN, 4)
    wait_for("the steps back", lambda: page.value("motion") == "ok", timeout=20)
    time.sleep(1.0)
    seen: list[str] = []
    for _ in range(20):
        moves = _robot(robot)["robot"]["counters"].get("moves", 0)
        time.sleep(0.6)  # a verdict read after the last step
        verdict = overlay.get_attribute("data-verdict")
        page.press(Keys.ARROW_UP)
        wait_for(
            "the answer",
            lambda m=moves: (
                page.value("motion") != ""
                and (
                    page.value("motion").startswith("refused")
                    or _robot(robot)["robot"]["counters"].get("moves", 0) > m
                )
            ),
        )
        time.sleep(0.3)
        motion = page.value("motion")
        assert (verdict == "refused") == motion.startswith("refused"), (verdict, motion, seen)
        seen.append(verdict)
        if verdict == "refused":
            assert "near" in seen  # the gauge warned before the wall
            return
    raise AssertionError(f"twenty steps toward the wall and no refusal: {seen}")


def _has_safety(robot: SimulatedServer) -> bool:
    try:
        with urllib.request.urlopen(robot.url + "/safety.json", timeout=5) as response:
            return bool(response.status == 200)
    except OSError:
        return False


def test_with_no_page_the_console_and_the_robot_idle(
    browser: Any, simulated: dict[str, Any]
) -> None:
    robot, console = simulated["spare"]
    browser.get("about:blank")  # no page of this console open
    time.sleep(2.5)  # the robot's capture lingers a second after the last ask
    first, cpu = _robot(robot), console.cpu_s()
    time.sleep(10.0)
    last, used = _robot(robot), console.cpu_s() - cpu
    requests = last["http"]["requests"] - first["http"]["requests"]
    assert requests <= 12, requests  # the heartbeat (1/s) and this test's own two
    assert last["robot"]["counters"]["frames"] == first["robot"]["counters"]["frames"]
    assert not last["robot"]["capturing"]  # the robot idles as with nobody connected
    assert used <= 0.5, f"{used:.2f} s of CPU in 10 s"


@pytest.fixture(scope="module")
def restartable(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[SimulatedServer, Any]]:
    """A robot on a port of its own (restarted on it by the tests) and a console on it."""
    folder = tmp_path_factory.mktemp("restartable")
    robot = SimulatedServer("lab", log_path=folder / "server.log")
    robot.start()
    console = None
    try:
        console = ConsoleProcess(robot.url, folder / "console.log")
        yield robot, console
    finally:
        if console is not None:
            assert "Traceback" not in console.stop()
        if robot._process is not None:
            os.kill(robot._process.pid, signal.SIGCONT)
        robot.stop()


def test_a_restarted_robot_is_live_again_within_5_s_with_its_new_tick_count(
    browser: Any, restartable: tuple[SimulatedServer, Any]
) -> None:
    robot, console = restartable
    page = Page(browser, console).open()
    time.sleep(3.0)  # an old TickCount well ahead of the new robot's first ones
    old_tick = page.number("tick_count_ms")
    robot.stop()
    wait_for("not live", lambda: page.state() != "live", timeout=10)
    robot.start()
    restarted = time.monotonic()
    page.wait_live(timeout=30)
    tick = page.number("tick_count_ms")
    took = time.monotonic() - restarted
    assert tick < old_tick  # the new robot's frames, not the old one's
    assert took <= 5.0, f"live {took:.1f} s after the robot answered again"
    current = _robot(robot)["robot"]["tick_count_ms"]
    assert abs(current - tick) < 2000


def test_a_stopped_robot_is_not_live_within_2_s_and_arrow_up_sends_no_move(
    browser: Any, restartable: tuple[SimulatedServer, Any]
) -> None:
    robot, console = restartable
    page = Page(browser, console).open()
    moves = _robot(robot)["robot"]["counters"].get("moves", 0)
    assert robot._process is not None
    pid = robot._process.pid
    os.kill(pid, signal.SIGSTOP)
    try:
        stopped = time.monotonic()
        wait_for("not live", lambda: page.state() != "live", timeout=10)
        assert time.monotonic() - stopped <= 2.0
        page.press(Keys.ARROW_UP)
        banner = page.by_id("banner")
        wait_for("the refusal", banner.is_displayed, timeout=10)
        assert "driving blind is refused" in banner.text
        age = page.by_id("age")
        assert age.is_displayed() and " s old" in age.text  # the frame greyed, its age on it
        assert page.by_id("frame").get_attribute("data-state") in ("stale", "offline")
    finally:
        os.kill(pid, signal.SIGCONT)
    page.wait_live(timeout=30)
    assert _robot(robot)["robot"]["counters"].get("moves", 0) == moves  # nothing was sent


def test_an_offline_robot_is_said_in_words(
    browser: Any, restartable: tuple[SimulatedServer, Any]
) -> None:
    robot, console = restartable
    page = Page(browser, console).open()
    robot.stop()
    try:
        offline = page.by_id("offline")
        wait_for("offline", lambda: page.state() == "offline", timeout=15)
        wait_for("the reason", lambda: "nothing listens at" in offline.text, timeout=15)
        assert offline.text.startswith("offline: the robot does not answer: nothing listens at")
        assert "Connect call failed" not in offline.text and "ssl" not in offline.text
    finally:
        robot.start()
    page.wait_live(timeout=30)


def _safety(fow: str, clearance_mm: float | None) -> dict[str, Any]:
    nearest = (
        None
        if clearance_mm is None
        else {"bearing_deg": 95, "range_mm": clearance_mm + 250, "source": "laser"}
    )
    moves = {"fow": fow, "bak": "ok", "lft": "ok", "rgh": "ok"}
    return {"moves": moves, "clearance_mm": clearance_mm, "nearest": nearest}


COLOURS = {"clear": "#3fb950", "near": "#d29922", "refused": "#ff4d4d"}


def test_the_footprint_and_the_gauge_say_what_the_move_will_answer(
    browser: Any, tmp_path: Path
) -> None:
    """A robot keeping issue 31's contract (a move answers what /safety.json said): clear,
    near (within two steps of the stop), refused; the footprint's colour each time, then
    ArrowUp, and the move's answer agrees with it."""
    from aiohttp.test_utils import TestServer

    fakes = load_module(Path(__file__).with_name("teleguide_fakes.py"))
    threaded = load_module(Path(__file__).resolve().parents[1] / "threaded_servers.py")
    loop = threaded.ThreadLoop()

    async def serve() -> tuple[Any, Any]:
        robot = fakes.FakeRobot(
            camera_model=fakes.fake_camera_model(),
            scan=fakes.scan_with({90: 2250}),
            verdicts_of_safety=True,
            safety_view=_safety("ok", 2000),
        )
        server = TestServer(robot.app(), host="127.0.0.1")
        await server.start_server()
        return robot, server

    robot, server = loop.call(serve)
    console = ConsoleProcess(str(server.make_url("")).rstrip("/"), tmp_path / "console.log")
    try:
        page = Page(browser, console).open()
        overlay, gauge = page.by_id("overlay"), page.by_id("gauge")
        cases = [
            ("clear", _safety("ok", 2000), "ok"),
            ("near", _safety("ok", 450), "ok"),
            ("refused", _safety("refused obstacle 250", 250), "refused obstacle 250"),
        ]
        for verdict, view, answer in cases:
            robot.safety_view = view
            wait_for(verdict, lambda v=verdict: overlay.get_attribute("data-verdict") == v)
            assert gauge.get_attribute("data-verdict") == verdict
            fills = "return Array.from(document.querySelectorAll('#overlay .edge'), (p) => p.getAttribute('stroke'))"  # noqa: E501
            drawn = wait_for("the path in the image", lambda f=fills: browser.execute_script(f))
            assert set(drawn) == {COLOURS[verdict]}
            assert str(round(view["clearance_mm"])) in page.text("clearance_mm")
            assert "5° left" in page.text("clearance_mm")  # bearing 95: the direction
            before = len(robot.moves)
            page.press(Keys.ARROW_UP)
            wait_for("the move", lambda b=before: len(robot.moves) > b)
            wait_for("its answer", lambda a=answer: page.value("motion") == a)
        banner = page.by_id("banner")
        assert banner.is_displayed() and banner.text.startswith("refused: obstacle 250 mm")
    finally:
        assert "Traceback" not in console.stop()
        loop.call(server.close)
        loop.close()
