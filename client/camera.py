"""The client's side of the camera model: keep it beside a recording, read it back, and choose
the registration the frames are fused with (said once). Fetching ``/camera.json`` from a live
server is :func:`client.fetch.camera_for`.

``camera`` registration is the default wherever a model is known; without one the thesis's
method is used, unless ``--registration camera`` was asked for explicitly (a usage error).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from client.config import UsageError
from client.fusion import FusionOptions
from client.fusion.frame import effective_registration
from client.fusion.options import Registration
from client.inputs import read_regular_file
from protocol.camera import (
    CAMERA_MODEL_FILE,
    CameraModelError,
    StereoHeadModel,
    build_camera_model,
    parse_camera_model,
)
from protocol.jsondoc import MAX_JSON_BYTES


@dataclass(frozen=True, slots=True)
class KnownCamera:
    """A camera model, or ``None``, and where it came from (or why there is none)."""

    model: StereoHeadModel | None
    source: str
    problem: CameraModelError | None = None
    """Why a document that was there is not a model, naming it (the command counts it)."""


def _load_camera_model(path: Path, max_json_bytes: int) -> StereoHeadModel:
    """A ``camera.json`` file, a regular one no longer than ``max_json_bytes``."""
    return parse_camera_model(read_regular_file(path, max_json_bytes), str(path), max_json_bytes)


def read_camera_model(path: Path, max_json_bytes: int = MAX_JSON_BYTES) -> StereoHeadModel:
    """``--camera-model FILE``; :class:`UsageError` naming the file when it cannot be used."""
    try:
        return _load_camera_model(path, max_json_bytes)
    except OSError as err:
        raise UsageError(f"cannot read camera model {path}: {err.strerror or err}") from err
    except CameraModelError as err:
        raise UsageError(str(err)) from err


def recorded_camera_models(
    files: Sequence[Path], given: Path | None, max_json_bytes: int = MAX_JSON_BYTES
) -> dict[Path, KnownCamera]:
    """Per folder of ``files``: ``--camera-model FILE``, else the folder's ``camera.json``.

    A recording's ``camera.json`` that cannot be used gives no model, with the reason as the
    :attr:`KnownCamera.problem` (the replies are still replayed, by the thesis's method).
    """
    if given is not None:
        known = KnownCamera(read_camera_model(given, max_json_bytes), f"camera model from {given}")
        return {path.parent: known for path in files}
    models: dict[Path, KnownCamera] = {}
    for folder in dict.fromkeys(path.parent for path in files):
        path = folder / CAMERA_MODEL_FILE
        if not path.exists():
            models[folder] = KnownCamera(None, f"no {CAMERA_MODEL_FILE} beside the replies")
            continue
        try:
            model = _load_camera_model(path, max_json_bytes)
        except OSError as err:
            problem = CameraModelError(f"{path}: {err.strerror or err}")
            models[folder] = KnownCamera(None, f"{path} is not a camera model", problem)
        except CameraModelError as err:
            models[folder] = KnownCamera(None, f"{path} is not a camera model", err)
        else:
            models[folder] = KnownCamera(model, f"camera model from {path}")
    return models


def save_camera_model(known: KnownCamera, folder: Path) -> Path | None:
    """Write the model as ``folder/camera.json`` (a stale one is removed when none is known)."""
    path = folder / CAMERA_MODEL_FILE
    if known.model is None:
        path.unlink(missing_ok=True)
        return None
    path.write_text(build_camera_model(known.model), encoding="utf-8")
    return path


def choose_registration(
    options: FusionOptions, known: KnownCamera, command: str
) -> tuple[FusionOptions, str]:
    """The options with the registration the frames will use, and the line that says so.

    The caller prints the line once, on stderr, when its output is open. Raises
    :class:`UsageError` when ``camera`` was asked for and no model is known.
    """
    chosen = effective_registration(options, known.model)
    asked = "registration" in options.model_fields_set
    if asked and options.registration is not chosen:
        raise UsageError(
            f"--registration camera needs a camera model, but {known.source}; give "
            "--camera-model FILE or --registration thesis"
        )
    why = (
        known.source if chosen is Registration.CAMERA else ("asked for" if asked else known.source)
    )
    said = f"morduc-client {command}: registration {chosen.value} ({why})"
    return options.model_copy(update={"registration": chosen}), said
