"""Edge detection of the thesis (4.3): OpenCV's Canny, then dilation."""

from __future__ import annotations

import cv2
import numpy as np

from client.fusion.options import FusionOptions
from protocol.image import Image, check_image

_DILATION_KERNEL = np.ones((3, 3), dtype=np.uint8)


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


def fusion_edges(eye: Image, options: FusionOptions) -> Image:
    """:func:`detect_edges` with the fusion's Canny options (thresholds, aperture, dilation,
    smoothing)."""
    return detect_edges(
        eye,
        options.canny_low_threshold,
        options.canny_high_threshold,
        options.canny_aperture,
        options.edge_dilation,
        blur=options.canny_blur_px,
    )


def edge_margin(options: FusionOptions) -> int:
    """Rows around a pixel its edge depends on: the smoothing, the gradients, the non-maximum
    suppression and the dilation each read a few."""
    blur, aperture, dilation = options.canny_blur_px, options.canny_aperture, options.edge_dilation
    return max(blur, 1) // 2 + aperture // 2 + 1 + max(dilation, 0)


def edges_in_rows(eye: Image, rows: slice, options: FusionOptions) -> Image:
    """:func:`detect_edges` with the fusion's options, of the rows ``rows`` only (zero
    elsewhere): the fusion looks at no others, and the rest of the image is not worth its
    Canny.

    The rows are searched with the margin the smoothing, the gradients, the non-maximum
    suppression and the dilation read around them, so each pixel in ``rows`` is classified
    from the same neighbourhood as in the whole image; only an edge chain that would reach a
    strong edge outside the margin is not followed there.

    ``eye`` may be BGR or already grey (the registered fusion converts its band rows once).

    Returns
    -------
    edges : (H, W) uint8
        255 on an edge inside ``rows``, 0 elsewhere.
    """
    height = eye.shape[0]
    start, stop, _ = rows.indices(height)
    edges = np.zeros(eye.shape[:2], dtype=np.uint8)
    if stop <= start:
        return edges
    margin = edge_margin(options)
    first, last = max(0, start - margin), min(height, stop + margin)
    found = fusion_edges(eye[first:last], options)
    edges[start:stop] = found[start - first : stop - first]
    return edges
