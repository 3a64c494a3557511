"""``morduc-lms200``: run an emulated LMS200 on a pty, or probe a real or emulated one.

    morduc-lms200 emulate --link /tmp/lms200 [--scene lab] [--baud 9600] [faults...]
    morduc-lms200 probe /dev/ttyUSB0 [--baud 38400] [--target-baud 500000]

``probe`` is the first thing to run with real hardware: it finds the scanner's line rate,
prints its status and one scan, and leaves it at rest (values on request). Errors are one
line on stderr; exit 2 when the port cannot be opened or the options are wrong, 3 when the
scanner does not answer, 1 for any other device error.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Sequence
from types import FrameType

from commandline.parser import EXIT_USAGE, OneLineParser
from commandline.runtime import quiet_opencv
from protocol.headers import BEYOND_MAX, NO_RETURN, NO_RETURN_CODES, build_data_header
from protocol.lms200.replies import Units
from protocol.lms200.telegram import BAUD_MODES, OperatingMode
from server.cliargs import DefaultsOnceFormatter, fraction, seconds
from server.errors import DeviceError, DeviceTimeoutError, SourceSpecError
from server.lms200.config import LMS200Config
from server.lms200.driver import LMS200Driver
from server.lms200.emulator import LMS200Emulator
from server.lms200.follow import FollowedRobot
from server.lms200.line import LMS200PortError
from server.lms200.scanner import DAZZLE, Faults, ScanProvider
from server.sim.robot import SimRobot
from server.sim.scene import SceneError, builtin_scene_names

logger = logging.getLogger(__name__)

EXIT_DEVICE = 1
EXIT_NO_ANSWER = 3


def _baud(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not one of {sorted(BAUD_MODES)}") from None
    if value not in BAUD_MODES:
        raise argparse.ArgumentTypeError(f"{value} is not one of {sorted(BAUD_MODES)}")
    return value


def _milliseconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of milliseconds: {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a number of milliseconds >= 0, got {text!r}")
    return value


def _error_code(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value not in NO_RETURN_CODES:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not an LMS200 no-return code ({BEYOND_MAX}..{NO_RETURN})"
        )
    return value


DESCRIPTION = (
    "The SICK LMS200 line: emulate a scanner on a pseudo-terminal for the server and the tests, "
    "or probe a real or emulated one."
)
EMULATE_DESCRIPTION = (
    "Run a software LMS200 behind a pty and a symlink to it (--link), answering the host's "
    "telegrams as the scanner does and streaming or sending scans of a simulator scene, at "
    "the line rate it is set to. Faults can be injected: garbage, bad CRCs, lost bytes, the "
    "device vanishing, delayed scans and error codes. With --follow the scans are cast from "
    "the pose a running morduc-server reports, so its robot sees what it drives toward."
)
PROBE_DESCRIPTION = (
    "The first thing to run with real hardware: find the scanner's line rate, print its "
    "status and one scan, and leave it at rest (values on request). Exit 2 when the port "
    "cannot be opened or an option is wrong, 3 when no LMS200 answers, 1 for another "
    "device error."
)


def _parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="morduc-lms200", description=DESCRIPTION, formatter_class=DefaultsOnceFormatter
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug details")
    commands = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser
    )

    emulate = commands.add_parser(
        "emulate",
        help="an LMS200 on a pseudo-terminal",
        description=EMULATE_DESCRIPTION,
        formatter_class=DefaultsOnceFormatter,
    )
    emulate.add_argument("--link", required=True, help="symlink to create for the pty")
    emulate.add_argument(
        "--scene",
        default="lab",
        help="simulator scene the scans come from: a built-in name "
        f"({', '.join(builtin_scene_names())}) or a .toml path, as morduc-server --scene",
    )
    emulate.add_argument(
        "--follow",
        metavar="URL",
        help="cast each scan from the robot pose the morduc-server at URL reports "
        "(http://HOST:PORT; give it the same --scene)",
    )
    emulate.add_argument("--baud", type=_baud, default=9600, help="line rate at power-up")
    emulate.add_argument(
        "--units", choices=("mm", "cm"), default="mm", help="units of the measured values"
    )
    emulate.add_argument(
        "--continuous", action="store_true", help="start streaming, as after a crashed host"
    )
    emulate.add_argument("--garbage-rate", type=fraction, default=0.0, help="bursts per telegram")
    emulate.add_argument("--corrupt-rate", type=fraction, default=0.0, help="bad CRCs per telegram")
    emulate.add_argument("--drop-rate", type=fraction, default=0.0, help="lost bytes per telegram")
    emulate.add_argument("--disconnect-every", type=seconds, metavar="S", help="vanish every S s")
    emulate.add_argument(
        "--disconnect-for",
        type=seconds,
        default=1.0,
        metavar="S",
        help="how long each vanishing lasts, in s",
    )
    emulate.add_argument(
        "--power-cycle-on-return",
        action="store_true",
        help="come back from a vanishing at 9600 baud and values on request, as after power-up",
    )
    emulate.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seeds the injected faults and the scans' noise, so a run can be repeated",
    )
    emulate.add_argument(
        "--delay-ms",
        type=_milliseconds,
        default=0.0,
        metavar="MS",
        help="time between a scan's measurement and its first byte on the line",
    )
    emulate.add_argument(
        "--error-rate",
        type=fraction,
        default=0.0,
        help="share of measured values replaced by --error-code (1: every value)",
    )
    emulate.add_argument(
        "--error-code",
        type=_error_code,
        default=DAZZLE,
        metavar="CODE",
        help=f"the no-return code injected ({BEYOND_MAX}..{NO_RETURN}; {DAZZLE}: dazzle)",
    )

    probe = commands.add_parser(
        "probe",
        help="print a scanner's status and one scan",
        description=PROBE_DESCRIPTION,
        formatter_class=DefaultsOnceFormatter,
    )
    probe.add_argument("url", help="serial URL: /dev/ttyUSB0, socket://host:port, a pty path")
    probe.add_argument("--baud", type=_baud, default=None, help="rate to try first")
    probe.add_argument("--target-baud", type=_baud, default=None, help="switch to this rate")
    probe.add_argument(
        "--timeout", type=seconds, default=10.0, metavar="S", help="give up after S seconds"
    )
    probe.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def scan_provider(scene: str, seed: int = 0) -> ScanProvider:
    """The scans for ``scene`` (the server's scene lookup): its robot at the start pose."""
    try:
        robot = SimRobot.from_scene(scene, seed=seed)
    except SceneError as err:
        raise SourceSpecError(f"cannot emulate scene {scene!r}: {err}") from err
    return robot.laser_scan


def _emulate(args: argparse.Namespace) -> int:
    faults = Faults(
        garbage_rate=args.garbage_rate,
        corrupt_rate=args.corrupt_rate,
        drop_rate=args.drop_rate,
        disconnect_every_s=args.disconnect_every,
        disconnect_for_s=args.disconnect_for,
        seed=args.seed,
        delay_ms=args.delay_ms,
        error_rate=args.error_rate,
        error_code=args.error_code,
    )
    provider: ScanProvider
    with contextlib.ExitStack() as stack:
        if args.follow is not None:
            try:
                provider = stack.enter_context(
                    FollowedRobot(args.scene, args.follow, seed=args.seed)
                )
            except SceneError as err:
                raise SourceSpecError(f"cannot emulate scene {args.scene!r}: {err}") from err
        else:
            provider = scan_provider(args.scene, args.seed)
        return _run_emulator(args, provider, faults)


def _run_emulator(args: argparse.Namespace, provider: ScanProvider, faults: Faults) -> int:
    emulator = LMS200Emulator(
        provider,
        args.link,
        baud=args.baud,
        units=Units.MM if args.units == "mm" else Units.CM,
        mode=OperatingMode.CONTINUOUS if args.continuous else OperatingMode.ON_REQUEST,
        faults=faults,
        power_cycle_on_return=args.power_cycle_on_return,
    )
    stop = threading.Event()

    def _on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    with emulator:
        print(f"LMS200 emulator on {emulator.path} at {args.baud} baud; Ctrl-C to stop", flush=True)
        while not stop.wait(1.0):
            pass
        logger.info("emulator counters: %s", emulator.stats())
    return 0


def _probe(args: argparse.Namespace) -> int:
    options: dict[str, object] = {"mode": "poll"}
    if args.baud is not None:
        options["baud"] = args.baud
    if args.target_baud is not None:
        options["target_baud"] = args.target_baud
    config = LMS200Config.from_url(args.url, **options)
    deadline = time.monotonic() + args.timeout
    with LMS200Driver(config).start(wait=True, timeout_s=args.timeout) as driver:
        status = driver.status()
        reading = driver.wait_for_scan(max(0.0, deadline - time.monotonic()))
        if reading is None:
            raise DeviceTimeoutError(f"LMS200 on {args.url} sent no scan in {args.timeout:g} s")
        summary = {
            "url": args.url,
            "status": status.summary(),
            "scan": reading.laser.summary(),
            "laser": list(reading.laser.samples),
        }
        if args.json:
            print(json.dumps(summary))
        else:
            print(f"LMS200 on {args.url} at {driver.stats()['baud']} baud")
            for key, value in status.summary().items():
                print(f"  {key}: {value}")
            scan = reading.laser.summary()
            print(
                f"scan: {scan['count']} samples, nearest {scan['min_mm']} mm, "
                f"{scan['no_return']} without return"
            )
            print("Data: " + build_data_header(reading.laser))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``morduc-lms200``."""
    args = _parser().parse_args(argv)
    level = (
        logging.DEBUG
        if args.verbose
        else (logging.INFO if args.command == "emulate" else logging.CRITICAL)
    )
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    quiet_opencv(bool(args.verbose))
    try:
        if args.command == "emulate":
            return _emulate(args)
        return _probe(args)
    except DeviceTimeoutError as err:  # before OSError: it is a TimeoutError too
        print(f"morduc-lms200: error: {err}", file=sys.stderr)
        return EXIT_NO_ANSWER
    except (LMS200PortError, SourceSpecError, ValueError, OSError) as err:
        print(f"morduc-lms200: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except DeviceError as err:
        print(f"morduc-lms200: error: {err}", file=sys.stderr)
        return EXIT_DEVICE
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
