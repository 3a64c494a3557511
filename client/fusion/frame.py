"""One stereo frame fused by the chosen registration: a table from method to eye fusion.

``camera`` registration needs the head's camera model; without one the thesis's method is
used (:func:`effective_registration` is the one place that decides).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from client.fusion.options import FusionOptions, Registration
from client.fusion.overlay import FusedEye, fuse_eye
from client.fusion.registered import EyeGeometry, StereoPartner, fuse_registered_eye
from client.fusion.stereo import EYE_VIEWS
from client.fusion.summary import FrameObstacle, HiddenReturn, frame_obstacles, frame_out_of_view
from protocol.camera import EyeSide, StereoHeadModel
from protocol.image import Image, split_stereo

Eyes = dict[EyeSide, Image]


class EyeFusion(Protocol):
    """Fuse one eye. In a stereoscopic view (``stereoscopic``) both eyes are seen at once:
    ``lead`` is the other eye once fused, whose labels this eye's follow (else ``None``)."""

    def __call__(
        self,
        eyes: Eyes,
        side: EyeSide,
        laser_scan: Any,
        options: FusionOptions,
        *,
        camera: StereoHeadModel | None,
        stereoscopic: bool,
        lead: FusedEye | None,
    ) -> FusedEye: ...


OTHER_SIDE = {EyeSide.LEFT: EyeSide.RIGHT, EyeSide.RIGHT: EyeSide.LEFT}


@dataclass(frozen=True, slots=True)
class FusedFrame:
    """The augmented frame as ``--eye`` shows it (one eye, both side by side, an anaglyph),
    each eye fused for it (``sides`` says which), and what the frame found: each obstacle
    once, and the returns out of view of every eye shown."""

    image: Image
    eyes: tuple[FusedEye, ...]
    sides: tuple[EyeSide, ...]
    obstacles: tuple[FrameObstacle, ...]
    out_of_view: tuple[HiddenReturn, ...]


def _thesis(
    eyes: Eyes,
    side: EyeSide,
    laser_scan: Any,
    options: FusionOptions,
    *,
    camera: StereoHeadModel | None,
    stereoscopic: bool,
    lead: FusedEye | None,
) -> FusedEye:
    # The thesis's strips lie on the same columns in both eyes (no disparity): each eye's
    # labels stand where its own edges put them.
    return fuse_eye(eyes[side], laser_scan, options)


def _camera(
    eyes: Eyes,
    side: EyeSide,
    laser_scan: Any,
    options: FusionOptions,
    *,
    camera: StereoHeadModel | None,
    stereoscopic: bool,
    lead: FusedEye | None,
) -> FusedEye:
    if camera is None:
        raise ValueError("registration camera needs a camera model")
    other = OTHER_SIDE[side]
    partner = StereoPartner(EyeGeometry.of(camera, other), lead) if stereoscopic else None
    return fuse_registered_eye(
        eyes[side],
        laser_scan,
        options,
        EyeGeometry.of(camera, side),
        (eyes[other], camera.eye(other).cx, camera.baseline_mm),
        partner=partner,
    )


EYE_FUSIONS: dict[Registration, EyeFusion] = {
    Registration.THESIS: _thesis,
    Registration.CAMERA: _camera,
}


def effective_registration(options: FusionOptions, camera: StereoHeadModel | None) -> Registration:
    """The method a frame is fused with: ``camera`` only where a camera model is known."""
    if options.registration is Registration.CAMERA and camera is None:
        return Registration.THESIS
    return options.registration


def fuse_frame(
    stereo_pair: Image,
    laser_scan: Any,
    options: FusionOptions,
    camera: StereoHeadModel | None = None,
) -> FusedFrame:
    """Split a stereo frame, fuse the laser onto the eye(s) ``options.eye`` chooses and
    compose them as it says (:data:`~client.fusion.stereo.EYE_VIEWS`).

    Parameters
    ----------
    stereo_pair : (H, 2W, 3) uint8 BGR
        Left and right eyes side by side; not modified.
    laser_scan : (181,) int
        Laser samples in mm.
    options : FusionOptions
        ``registration`` chooses the method (see :func:`effective_registration`).
    camera : StereoHeadModel, optional
        The head's camera model, for ``camera`` registration.

    Returns
    -------
    FusedFrame
        (H, W, 3) for one eye and the anaglyph, (H, 2W, 3) with both eyes side by side
        (``both``, ``side-by-side``); ``eyes`` in the order of the view's sides (in a
        stereoscopic view the second eye's labels follow the first's, on the same rows
        shifted by their obstacle's disparity); the obstacles each listed once
        (:mod:`client.fusion.summary`).
    """
    left, right = split_stereo(stereo_pair)
    images = {EyeSide.LEFT: left, EyeSide.RIGHT: right}
    fuse = EYE_FUSIONS[effective_registration(options, camera)]
    view = EYE_VIEWS[options.eye]
    fused: list[FusedEye] = []
    for side in view.sides:
        lead = fused[0] if view.stereoscopic and fused else None
        stereoscopic = view.stereoscopic
        fused.append(
            fuse(
                images,
                side,
                laser_scan,
                options,
                camera=camera,
                stereoscopic=stereoscopic,
                lead=lead,
            )
        )
    shown = tuple(zip(view.sides, fused, strict=True))
    obstacles = frame_obstacles(shown, options)
    return FusedFrame(
        view.compose(*(eye.image for eye in fused)),
        tuple(fused),
        view.sides,
        obstacles,
        frame_out_of_view(shown, obstacles),
    )


def fuse_stereo(stereo_pair: Image, laser_scan: Any, options: FusionOptions) -> FusedFrame:
    """:func:`fuse_frame` by the thesis's method, whatever ``options.registration`` says."""
    thesis = options.model_copy(update={"registration": Registration.THESIS})
    return fuse_frame(stereo_pair, laser_scan, thesis)
