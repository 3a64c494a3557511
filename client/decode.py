"""``morduc-client decode``: print what recorded Morduc replies carry."""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

from client.inputs import read_reply_file
from protocol.errors import ProtocolError
from protocol.names import RESOURCE_HEADER
from protocol.reply import MorducReply
from protocol.resources import Resource, parse_resource

_NAME_RESOURCE = re.compile(r"(?P<resource>[A-Za-z]+(?:\.[A-Za-z]+)?\.(?:jpg|txt))", re.I)


def resource_of(reply: MorducReply, path: Path | None = None) -> Resource | None:
    """The resource a recorded reply answers: its header, else its file name, else unknown.

    File names such as ``0003_datilaserandimg.fow.jpg.http`` name their resource.
    """
    named = reply.header(RESOURCE_HEADER)
    if named is not None:
        return parse_resource(named)
    if path is not None:
        matches = _NAME_RESOURCE.findall(path.name)
        if matches:
            try:
                return parse_resource(matches[-1])
            except ProtocolError:
                return None
    return None


def describe(reply: MorducReply, resource: Resource | None) -> dict[str, Any]:
    """Every decoded field of ``reply`` as a JSON-ready dictionary; raises on bad parts."""
    if resource is not None:
        reply.check(resource)
    odometry = reply.odometry
    laser = reply.laser
    stereo = reply.stereo_laser
    out: dict[str, Any] = {
        "status": reply.status,
        "reason": reply.reason,
        "resource": resource.name if resource is not None else None,
        "odometry": odometry.to_dict() if odometry is not None else None,
        "laser": None,
        "content_type": reply.content_type,
        "body_bytes": len(reply.body),
        "headers": [list(h) for h in reply.headers],
    }
    if laser is not None:
        out["laser"] = {**laser.summary(), "samples": list(laser.samples)}
    if stereo is not None:
        out["stereo_laser"] = {**stereo.summary(), "samples": list(stereo.samples)}
    return out


def _text(path: Path, info: dict[str, Any]) -> str:
    resource = info["resource"] or "(resource unknown)"
    lines = [f"{path}: {info['status']} {info['reason']} {resource}"]
    odo = info["odometry"]
    if odo is not None:
        x = "unknown" if odo["x_mm"] is None else f"{odo['x_mm']:g} mm"
        lines.append(
            f"  odometry: tick {odo['tick_count_ms']} ms, x {x}, y {odo['y_mm']:g} mm, "
            f"theta {odo['theta_deg']:g} deg, collisions 0x{odo['collisions']:04x}, "
            f"minlas {odo['min_laser_mm']} mm"
        )
    for key in ("laser", "stereo_laser"):
        laser = info.get(key)
        if laser is not None:
            low = "none" if laser["min_mm"] is None else f"{laser['min_mm']} mm"
            lines.append(
                f"  {key.replace('_', ' ')}: {laser['count']} samples, min {low}, "
                f"{laser['no_return']} no-return"
            )
    lines.append(f"  body: {info['content_type'] or 'no content type'}, {info['body_bytes']} bytes")
    return "\n".join(lines)


def run_decode(args: argparse.Namespace) -> int:
    """Decode each file; a malformed one is reported on stderr and makes the exit code 1."""
    override = args.resource
    failed = 0
    for name in args.files:
        path = Path(name)
        try:
            reply = read_reply_file(path)
            resource = override if override is not None else resource_of(reply, path)
            info = describe(reply, resource)
        except (OSError, ProtocolError) as err:
            reason = err.strerror if isinstance(err, OSError) and err.strerror else err
            print(f"morduc-client decode: {path}: {reason}", file=sys.stderr)
            failed += 1
            continue
        if args.json:
            print(json.dumps({"file": str(path), **info}))
        else:
            print(_text(path, info))
    return 1 if failed else 0


def resource_arg(text: str) -> Resource:
    """An argparse type: a Morduc resource name such as ``laser.fow.txt``."""
    try:
        return parse_resource(text)
    except ProtocolError as err:
        raise argparse.ArgumentTypeError(str(err)) from err


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``decode`` on the client's command line."""
    parser = subparsers.add_parser(
        "decode",
        help="print the odometry, laser summary and body of recorded .http replies",
        description="Decode recorded Morduc replies (raw HTTP as on the wire, e.g. curl -si). "
        "The resource is taken from --resource, an X-Morduc-Resource header or the file name "
        "(e.g. 0001_laser.fow.txt.http); when known, missing parts are errors.",
    )
    parser.add_argument("files", nargs="+", metavar="FILE", help="recorded .http replies")
    parser.add_argument("--json", action="store_true", help="one JSON object per file")
    parser.add_argument(
        "--resource", type=resource_arg, default=None, help="the resource every file answers"
    )
    parser.set_defaults(func=run_decode)
