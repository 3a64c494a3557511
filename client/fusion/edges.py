"""Edge detection of the thesis (4.3): split the stereo frame, OpenCV's Canny, dilation."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

Image = npt.NDArray[np.uint8]

_DILATION_KERNEL = np.ones((3, 3), dtype=np.uint8)


def check_image(image: Any, name: str, channels: int | None = 3) -> Image:
    """Check that ``image`` is a ``uint8`` image with ``channels`` (``None``: grey, 2-D).

    Raises ``TypeError``/``ValueError`` naming the argument.
    """
    if not isinstance(image, np.ndarray):
        raise TypeError(f"{name} must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise TypeError(f"{name} must have dtype uint8, got {image.dtype}")
    if channels is None:
        if image.ndim != 2:
            raise ValueError(f"{name} must be 2-D (H, W), got shape {image.shape}")
    elif image.ndim != 3 or image.shape[2] != channels:
        raise ValueError(f"{name} must have shape (H, W, {channels}), got {image.shape}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"{name} is empty: shape {image.shape}")
    return image


def split_stereo(stereo_pair: Image) -> tuple[Image, Image]:
    """Split a side-by-side stereo frame at ``W`` into its left and right eyes.

    Parameters
    ----------
    stereo_pair : (H, 2W, 3) uint8
        The left eye then the right eye, as the Morduc server sends them.

    Returns
    -------
    left, right : (H, W, 3) uint8
        Views into ``stereo_pair``; copy before writing into them.
    """
    check_image(stereo_pair, "stereo_pair")
    width2 = stereo_pair.shape[1]
    if width2 % 2:
        raise ValueError(f"stereo_pair width {width2} is odd: expected two eyes of equal width")
    width = width2 // 2
    return stereo_pair[:, :width], stereo_pair[:, width:]


def detect_edges(
    eye: Image,
    low_threshold: float = 50.0,
    high_threshold: float = 150.0,
    aperture: int = 3,
    dilation: int = 1,
    *,
    blur: int = 5,
) -> Image:
    """The thesis's black-and-white edge image: Canny on the grey eye, then dilated.

    Canny as the thesis describes it (2.2.2): Gaussian smoothing, Sobel gradients,
    non-maximum suppression and hysteresis; the smoothing is done here because OpenCV's
    ``cv2.Canny`` leaves it out.

    Parameters
    ----------
    eye : (H, W, 3) uint8 BGR or (H, W) uint8 grey
        One camera image; not modified.
    low_threshold, high_threshold : float
        Canny's hysteresis thresholds (``threshold1``, ``threshold2``).
    aperture : {3, 5, 7}
        Canny's Sobel aperture.
    dilation : int
        Number of 3x3 dilations thickening the edges; 0 keeps Canny's thin edges.
    blur : int
        Width of the Gaussian smoothing mask (odd); 0 or 1 smooths nothing.

    Returns
    -------
    edges : (H, W) uint8
        255 on an edge, 0 elsewhere.
    """
    if not isinstance(eye, np.ndarray) or eye.ndim == 2:
        grey = check_image(eye, "eye", channels=None)
    else:
        grey = np.asarray(cv2.cvtColor(check_image(eye, "eye"), cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    if aperture not in (3, 5, 7):
        raise ValueError(f"aperture must be 3, 5 or 7, got {aperture}")
    if dilation < 0:
        raise ValueError(f"dilation must be >= 0, got {dilation}")
    if blur > 1:
        if blur % 2 == 0:
            raise ValueError(f"blur must be odd, got {blur}")
        grey = np.asarray(cv2.GaussianBlur(grey, (blur, blur), 0), dtype=np.uint8)
    edges = cv2.Canny(grey, low_threshold, high_threshold, apertureSize=aperture)
    if dilation:
        edges = cv2.dilate(edges, _DILATION_KERNEL, iterations=dilation)
    return np.asarray(edges, dtype=np.uint8)
