"""How the eyes of the stereo head are shown: one eye, both for a screen, or a stereoscopic view.

The 3MORDUC theme is seeing the robot's surroundings in depth. Besides one eye or both eyes
side by side on the page, two stereoscopic views put each eye before the viewer's own eye: a
red/cyan anaglyph (one image, watched through red/cyan glasses) and a full-width side by side
(each eye at full resolution, left half and right half, as a headset splits it). Pure
``ndarray -> ndarray`` functions; :data:`EYE_VIEWS` is the one table of what each
:class:`~client.fusion.options.Eye` fuses and how it composes the result.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from client.fusion.options import Eye
from protocol.camera import EyeSide
from protocol.image import Image, ImageError, check_image

RED, GREEN, BLUE = 2, 1, 0
"""Channel indexes of a BGR image."""


def _check_pair(left: object, right: object) -> tuple[Image, Image]:
    left_eye = check_image(left, "left")
    right_eye = check_image(right, "right")
    if left_eye.shape != right_eye.shape:
        raise ImageError(
            f"left and right must have the same shape, got {left_eye.shape} and {right_eye.shape}"
        )
    return left_eye, right_eye


def anaglyph(left: Image, right: Image) -> Image:
    """The red/cyan anaglyph of two eyes: red from the left eye, green and blue from the right.

    Through red/cyan glasses (red filter on the left eye) each eye sees its own camera, so
    the scene and an overlay registered in each eye stand at their depth.

    Parameters
    ----------
    left, right : (H, W, 3) uint8 BGR
        The two eyes, augmented or not; not modified.

    Returns
    -------
    (H, W, 3) uint8 BGR
        A new image: ``[..., 2]`` is ``left[..., 2]``, ``[..., :2]`` is ``right[..., :2]``.
    """
    left_eye, right_eye = _check_pair(left, right)
    out = np.empty(left_eye.shape, dtype=np.uint8)
    out[..., BLUE] = right_eye[..., BLUE]
    out[..., GREEN] = right_eye[..., GREEN]
    out[..., RED] = left_eye[..., RED]
    return out


def side_by_side(left: Image, right: Image) -> Image:
    """Both eyes at full resolution, the left eye on the left: ``(H, 2W, 3)``, a new image."""
    left_eye, right_eye = _check_pair(left, right)
    return np.hstack([left_eye, right_eye])


def _only(eye: Image) -> Image:
    return check_image(eye, "eye")


@dataclass(frozen=True, slots=True)
class EyeView:
    """What one eye choice fuses and shows.

    ``sides`` are the eyes fused, in the order ``compose`` takes their images;
    ``stereoscopic`` says the viewer's two eyes see the two images at once (the brain fuses
    them), so a label must stand on the same rows in both, shifted only by its obstacle's
    disparity.
    """

    sides: tuple[EyeSide, ...]
    compose: Callable[..., Image]
    stereoscopic: bool = False


EYE_VIEWS: dict[Eye, EyeView] = {
    Eye.LEFT: EyeView((EyeSide.LEFT,), _only),
    Eye.RIGHT: EyeView((EyeSide.RIGHT,), _only),
    Eye.BOTH: EyeView((EyeSide.LEFT, EyeSide.RIGHT), side_by_side),
    Eye.ANAGLYPH: EyeView((EyeSide.LEFT, EyeSide.RIGHT), anaglyph, stereoscopic=True),
    Eye.SIDE_BY_SIDE: EyeView((EyeSide.LEFT, EyeSide.RIGHT), side_by_side, stereoscopic=True),
}


def show_eyes(eye: Eye, eyes: dict[EyeSide, Image]) -> Image:
    """The image the eye choice ``eye`` shows of ``eyes`` (each (H, W, 3) uint8 BGR).

    One eye is returned as it is (no copy); two are composed into a new image.
    """
    view = EYE_VIEWS[eye]
    return view.compose(*(eyes[side] for side in view.sides))
