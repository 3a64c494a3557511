"""``morduc-stereo``: calibrate a stereo head, scan one pair, evaluate a scan, export a camera.

Bad input gives one ``morduc-stereo: error: ...`` line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from commandline.parser import EXIT_USAGE, OneLineParser
from commandline.runtime import keep_frame_buffers, quiet_opencv
from protocol.errors import ProtocolError
from protocol.headers import build_data_header
from protocol.laserscan import to_json, to_laser_data
from server.cliargs import DefaultsOnceFormatter, finite, positive
from server.sources.base import CameraModel
from server.stereo.calibration import (
    CalibrationError,
    Image,
    StereoCalibration,
    calibrate_chessboard,
    expand_images,
    load_calibration,
    save_calibration,
)
from server.stereo.evaluate import evaluate_disparity, read_disparity
from server.stereo.scan import MATCHERS, REDUCERS, ScanConfig, StereoScanError, StereoScanner

PROG = "morduc-stereo"


def _board(text: str) -> tuple[int, int]:
    columns, sep, rows = text.lower().partition("x")
    if not sep or not columns.isdigit() or not rows.isdigit() or int(columns) < 2 or int(rows) < 2:
        raise argparse.ArgumentTypeError(f"board must be COLSxROWS inner corners, got {text!r}")
    return int(columns), int(rows)


def _add_camera_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("camera (a calibration file, or a rectified pinhole pair)")
    group.add_argument("--calib", type=Path, help="calibration file from 'calibrate'")
    group.add_argument("--focal-px", type=positive, help="rectified focal length (px)")
    group.add_argument("--baseline-mm", type=positive, help="baseline (mm)")
    group.add_argument("--cx", type=finite, help="principal point x (px)")
    group.add_argument("--cy", type=finite, help="principal point y (px)")
    group.add_argument(
        "--doffs", type=finite, default=0.0, help="x-difference of the principal points (px)"
    )


def _add_scan_options(parser: argparse.ArgumentParser) -> None:
    _add_camera_options(parser)
    parser.add_argument("--left", required=True, type=Path, help="left image")
    parser.add_argument("--right", required=True, type=Path, help="right image")
    group = parser.add_argument_group("scan")
    group.add_argument("--row", type=int, help="rectified image row (default: the principal row)")
    group.add_argument("--method", choices=REDUCERS, default="median", help="window reducer")
    group.add_argument("--matcher", choices=MATCHERS, default="bm", help="block matcher")
    group.add_argument("--block-size", type=int, default=21, help="block side (odd)")
    group.add_argument(
        "--num-disparities", type=int, default=64, help="disparity search (multiple of 16)"
    )
    group.add_argument("--search-range", type=int, default=9, help="rows of the window (odd)")
    group.add_argument(
        "--paper",
        action="store_true",
        help="the paper's matcher settings (no LR check, no consensus)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The ``morduc-stereo`` argument parser."""
    parser = OneLineParser(
        prog=PROG,
        description="The stereo head's tools: calibrate it from chessboard pairs, scan one "
        "image pair into a laser scan, evaluate a scan against ground truth, write an ideal "
        "camera's calibration file.",
        formatter_class=DefaultsOnceFormatter,
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress")
    commands = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser
    )

    def command(name: str, summary: str, description: str) -> argparse.ArgumentParser:
        return commands.add_parser(
            name, help=summary, description=description, formatter_class=DefaultsOnceFormatter
        )

    calibrate = command(
        "calibrate",
        "stereo calibration from chessboard pairs",
        "Find the chessboard in each left/right pair, calibrate both eyes and the pair, and "
        "write the calibration file that morduc-server --calib and the other commands read. "
        "Pairs where the board is not found are listed and left out.",
    )
    calibrate.add_argument("--left", required=True, help="glob of the left images (quote it)")
    calibrate.add_argument("--right", required=True, help="glob of the right images")
    calibrate.add_argument(
        "--board", type=_board, default=(9, 6), help="inner corners COLSxROWS (default: 9x6)"
    )
    calibrate.add_argument("--square-mm", type=positive, required=True, help="square side (mm)")
    calibrate.add_argument("--out", type=Path, required=True, help="calibration file to write")

    scan = command(
        "scan",
        "the stereo laser scan of one pair",
        "Rectify the rows around the scan row, block-match them and reduce each bearing's "
        "window of disparities to a range: a summary line, --json (sensor_msgs/LaserScan) or "
        "--data (the Morduc Laser/.../ line).",
    )
    _add_scan_options(scan)
    out = scan.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print sensor_msgs/LaserScan JSON")
    out.add_argument("--data", action="store_true", help="print the Morduc Laser/.../ line")

    evaluate = command(
        "eval",
        "a scan against a ground-truth disparity map",
        "Scan one pair and compare each bearing with a ground-truth disparity image of the "
        "left view: one line per bearing and a summary (coverage, share within tolerance, "
        "median error).",
    )
    _add_scan_options(evaluate)
    evaluate.add_argument("--truth", required=True, type=Path, help="left-view disparity image")
    evaluate.add_argument(
        "--truth-scale", type=positive, default=1.0, help="stored value per px of disparity"
    )
    evaluate.add_argument("--tolerance-px", type=positive, default=1.0, help="what counts as right")
    evaluate.add_argument("--json", action="store_true", help="print the summary as JSON")

    export = command(
        "export-camera",
        "write an ideal camera's calibration file",
        "Write the calibration file of an ideal, already rectified pinhole pair (no "
        "distortion), for cameras whose intrinsics are known without calibrating them.",
    )
    for name in ("width", "height"):
        export.add_argument(f"--{name}", type=int, required=True, help=f"image {name} (px)")
    export.add_argument("--fx", type=positive, required=True, help="focal length in x (px)")
    export.add_argument("--fy", type=positive, required=True, help="focal length in y (px)")
    export.add_argument("--baseline-mm", type=positive, required=True, help="baseline (mm)")
    export.add_argument("--cx", type=finite, required=True, help="principal point x (px)")
    export.add_argument("--cy", type=finite, required=True, help="principal point y (px)")
    export.add_argument("--out", type=Path, required=True, help="calibration file to write")
    return parser


def _read(path: Path) -> Image:
    if not path.is_file():
        why = "is not a file" if path.exists() else "does not exist"
        raise StereoScanError(f"image {path} {why}")
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise StereoScanError(f"cannot read image {path}")
    return np.asarray(image, np.uint8)


def _scanner(args: argparse.Namespace, left: Image) -> StereoScanner:
    changes: dict[str, Any] = {
        "scan_row": args.row,
        "method": args.method,
        "matcher": args.matcher,
        "block_size": args.block_size,
        "num_disparities": args.num_disparities,
        "search_range": args.search_range,
    }
    config = ScanConfig.paper(**changes) if args.paper else ScanConfig(**changes)
    pinhole = (args.focal_px, args.baseline_mm, args.cx, args.cy)
    if args.calib is not None:
        if any(v is not None for v in pinhole):
            raise StereoScanError("give either --calib or --focal-px/--baseline-mm/--cx/--cy")
        return StereoScanner(load_calibration(args.calib).rectify(), config)
    if any(v is None for v in pinhole):
        raise StereoScanError(
            "the camera is unknown: give --calib FILE, or all of --focal-px, --baseline-mm, "
            "--cx and --cy"
        )
    height, width = left.shape[:2]
    model = CameraModel(
        width=width,
        height=height,
        fx=args.focal_px,
        fy=args.focal_px,
        cx=args.cx,
        cy=args.cy,
        baseline_mm=args.baseline_mm,
    )
    return StereoScanner.from_camera_model(model, config, doffs=args.doffs)


def _pair(args: argparse.Namespace) -> tuple[Image, Image]:
    left, right = _read(args.left), _read(args.right)
    if left.shape != right.shape:
        raise StereoScanError(
            f"{args.left} is {left.shape[1]}x{left.shape[0]} but {args.right} is "
            f"{right.shape[1]}x{right.shape[0]}"
        )
    return left, right


def _calibrate(args: argparse.Namespace) -> int:
    result = calibrate_chessboard(
        expand_images(args.left), expand_images(args.right), args.board, args.square_mm
    )
    save_calibration(result.calibration, args.out)
    c = result.calibration
    print(f"pairs used: {len(result.pairs_used)}, rejected: {len(result.pairs_rejected)}")
    for rejected in result.pairs_rejected:
        print(f"  no board: {rejected}")
    print(
        f"RMS reprojection error: {result.rms_px:.4f} px (left {result.rms_left_px:.4f}, "
        f"right {result.rms_right_px:.4f})"
    )
    print(f"baseline: {c.baseline_mm:.3f} mm, T = {np.round(c.translation, 3).tolist()} mm")
    print(f"wrote {args.out}")
    return 0


def _scan(args: argparse.Namespace) -> int:
    left, right = _pair(args)
    scanner = _scanner(args, left)
    scan = scanner.scan_pair(left, right)
    if args.json:
        print(to_json(scan))
    elif args.data:
        print(build_data_header(to_laser_data(scan)))
    else:
        ranges = scan.array()
        finite = ranges[np.isfinite(ranges)]
        print(
            f"row {scanner.scan_row}: {ranges.size} rays {scan.angle_min:.5f}..{scan.angle_max:.5f}"
            f" rad, {finite.size} ranges"
            + (f" {finite.min():.3f}..{finite.max():.3f} m" if finite.size else "")
            + f", {int(np.isposinf(ranges).sum())} +inf, {int(np.isnan(ranges).sum())} NaN"
        )
    return 0


def _eval(args: argparse.Namespace) -> int:
    left, right = _pair(args)
    scanner = _scanner(args, left)
    truth = read_disparity(args.truth, args.truth_scale)
    result = evaluate_disparity(scanner, left, right, truth, args.tolerance_px)
    summary = result.summary() | {"row": scanner.scan_row, "method": args.method}
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"{'angle_deg':>9} {'column':>6} {'truth_px':>8} {'scan_px':>8} {'error_px':>8}")
    for angle, column, true, est, err in zip(
        np.degrees(result.angles),
        result.columns,
        result.truth,
        result.estimate,
        result.error,
        strict=True,
    ):
        print(f"{angle:9.2f} {column:6d} {true:8.2f} {est:8.2f} {err:8.2f}")
    print(
        f"row {scanner.scan_row}, {args.method}: {summary['reported']} of {summary['known']} "
        f"bearings with known truth have a range (coverage {summary['coverage']:.1%}); "
        f"{summary['within']:.1%} of those within {args.tolerance_px:g} px "
        f"({summary['within_of_known']:.1%} of all known); median |error| "
        f"{summary['median_abs_error_px']} px"
    )
    return 0


def _export(args: argparse.Namespace) -> int:
    model = CameraModel(
        width=args.width,
        height=args.height,
        fx=args.fx,
        fy=args.fy,
        cx=args.cx,
        cy=args.cy,
        baseline_mm=args.baseline_mm,
    )
    save_calibration(StereoCalibration.from_camera_model(model), args.out)
    print(f"wrote {args.out}")
    return 0


_COMMANDS = {"calibrate": _calibrate, "scan": _scan, "eval": _eval, "export-camera": _export}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``morduc-stereo``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    quiet_opencv(args.verbose)
    keep_frame_buffers()
    try:
        return _COMMANDS[args.command](args)
    except (CalibrationError, StereoScanError, ProtocolError, OSError, cv2.error) as err:
        message = str(err).strip().splitlines()[-1] if str(err).strip() else type(err).__name__
        print(f"{PROG}: error: {message}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
