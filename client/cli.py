"""``morduc-client``: the client's command line (run | replay | record | decode | teleguide)."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence

from commandline.parser import OneLineParser
from commandline.runtime import keep_frame_buffers, one_blas_thread, quiet_opencv


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    from client import commands, decode  # they load numpy: after one_blas_thread()

    parser = OneLineParser(
        prog="morduc-client",
        description="Headless 3MORDUC teleguide client: fetch frames from a Morduc server, "
        "fuse the laser onto the camera image, write augmented JPEGs.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser] = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser
    )
    commands.add_parsers(subparsers)
    decode.add_parser(subparsers)
    return parser


def one_opencv_thread() -> None:
    """Fuse each frame on one thread: a frame's Canny and blends take a few milliseconds, less
    than OpenCV's thread pool costs to wake and join on every call (about 20 % more CPU over a
    replay here), and the robot server often shares the machine's cores."""
    import cv2

    cv2.setNumThreads(1)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    one_blas_thread()
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    quiet_opencv(args.verbose > 0)
    one_opencv_thread()
    keep_frame_buffers()
    try:
        code: int = args.func(args)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `morduc-client decode ... | head`: the reader has gone
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that the exit's flush does not fail again
        return 1
    return code


if __name__ == "__main__":
    sys.exit(main())
