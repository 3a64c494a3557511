"""The fusion's settings: every option of the thesis's AR4MORDUC application (chapter 5).

One frozen pydantic model, readable from a TOML file or built from command-line flags.
"""

from __future__ import annotations

import enum
from typing import Self

from pydantic import BaseModel, ConfigDict, Field, model_validator

from protocol.headers import AHEAD_BEARING

MAX_MM = 100_000
"""Distances are at most 100 m (the LMS200 measures to 80 m): every option has finite bounds."""
MAX_PX = 8192
MAX_GRADIENT = 100_000.0
"""Canny's gradients stay far below this even for a 7x7 Sobel aperture."""


class Mode(enum.StrEnum):
    """The thesis's three teleguiding modes (section 5.8)."""

    COLORS_AND_LINES = "colors+lines"
    LINES = "lines"
    COLORS = "colors"

    @property
    def colors(self) -> bool:
        """Whether this mode colours the obstacles' edges and surfaces."""
        return self is not Mode.LINES

    @property
    def lines(self) -> bool:
        """Whether this mode draws lines and distance labels towards the obstacles."""
        return self is not Mode.COLORS


class Registration(enum.StrEnum):
    """How the laser is laid over the image: the head's geometry, or the thesis's strips."""

    CAMERA = "camera"
    THESIS = "thesis"


class Eye(enum.StrEnum):
    """Which eyes of the stereo head are augmented and how they are shown (thesis 4.2: one eye,
    or both): one eye, both side by side for a screen, or a stereoscopic view of both (a
    red/cyan anaglyph, or full-width side by side for a headset), each eye registered."""

    LEFT = "left"
    RIGHT = "right"
    BOTH = "both"
    ANAGLYPH = "anaglyph"
    SIDE_BY_SIDE = "side-by-side"


class FusionOptions(BaseModel):
    """The laser-on-video fusion's parameters, each with its meaning in the thesis.

    Distances are millimetres, sizes pixels of one eye's image, angles degrees.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    # Edge Detection Options (thesis 4.3, 5.7): Canny (which first smooths the image with a
    # Gaussian mask, thesis 2.2.2; OpenCV's cv2.Canny does not), then a dilation.
    canny_blur_px: int = Field(
        5,
        ge=0,
        le=31,
        description="Gaussian mask width smoothing the image before Canny (odd; 0 or 1: none)",
    )
    canny_low_threshold: float = Field(
        50.0,
        ge=0,
        le=MAX_GRADIENT,
        description="Canny hysteresis: the gradient an edge may fall to (threshold1)",
    )
    canny_high_threshold: float = Field(
        150.0,
        ge=0,
        le=MAX_GRADIENT,
        description="Canny hysteresis: the gradient an edge must reach (threshold2)",
    )
    canny_aperture: int = Field(3, ge=3, le=7, description="Sobel aperture of Canny: 3, 5 or 7")
    edge_dilation: int = Field(
        1, ge=0, le=10, description="3x3 dilations of the edge image that thicken the edges"
    )

    # Laser Options (thesis 5.4): the colour scale of figure 4.7.
    min_laser_dist_mm: int = Field(
        200, ge=0, le=MAX_MM, description="MIN LASER DIST: a NEAR OBJECT at or under it is pure red"
    )
    max_laser_dist_mm: int = Field(
        4000, gt=0, le=MAX_MM, description="MAX LASER DIST: a FAR OBJECT at or beyond it has no red"
    )
    laser_disparity: float = Field(
        1.0, gt=0, le=255, description="Laser Disparity: GREEN = 255 - RED / disparity"
    )

    # Laser Map Alignment (thesis 5.6): the bearings the camera sees, and the map's alpha.
    # The defaults fit the Morduc camera, HFOV = 2 atan(3.33 mm / 4 mm), about 80 degrees.
    laser_left_deg: int = Field(
        40, ge=0, le=AHEAD_BEARING, description="Lft Laser: degrees kept left of bearing 90"
    )
    laser_right_deg: int = Field(
        40, ge=0, le=AHEAD_BEARING, description="Rgt Laser: degrees kept right of bearing 90"
    )
    alpha: float = Field(
        1.0, ge=0, le=1, description="Alpha of the laser colour map added onto the pixels"
    )

    # Teleguide Options (thesis 5.5) and the surface height (thesis 4.5).
    map_top_px: int = Field(
        0,
        ge=0,
        le=MAX_PX,
        description="Space from the top of the image to the colour map, in pixels",
    )
    object_threshold_mm: int = Field(
        300,
        gt=0,
        le=MAX_MM,
        description="Threshold for different-object recognition between lines",
    )
    max_line_dist_mm: int = Field(
        2500,
        ge=0,
        le=MAX_MM,
        description="MAX distance for lines: only obstacles this near get lines",
    )
    surface_height_px: int = Field(
        40,
        ge=0,
        le=MAX_PX,
        description="Height of the coloured obstacle surface above its base edge",
    )

    # The registered method (``registration = camera``): the camera model places each
    # bearing; the thesis's strips, lowest edges and pixel heights above are not used.
    registration: Registration = Field(
        Registration.CAMERA,
        description="camera: place the laser through the head's camera model (when the server "
        "or the recording has one, else thesis); thesis: equal strips and edges (thesis 4.5)",
    )
    band_height_mm: int = Field(
        800,
        gt=0,
        le=MAX_MM,
        description="camera: colour each obstacle from the floor up to this height at most "
        "(lower where the two eyes see it end)",
    )
    floor_margin_mm: int = Field(
        35,
        ge=0,
        le=MAX_MM,
        description="camera: leave this much above the floor contact uncoloured",
    )
    surface_alpha: float = Field(
        0.6, ge=0, le=1, description="camera: alpha of a near obstacle's surface (edges: 1)"
    )

    # Teleguiding Modes (thesis 5.8) and the eye (thesis 4.2).
    mode: Mode = Field(Mode.COLORS_AND_LINES, description="colors+lines, lines or colors")
    eye: Eye = Field(
        Eye.LEFT,
        description="the eyes augmented: left, right, both (side by side for a screen), "
        "anaglyph (red/cyan glasses) or side-by-side (full width, for a headset)",
    )

    @model_validator(mode="after")
    def _check_ranges(self) -> Self:
        if self.canny_blur_px > 1 and self.canny_blur_px % 2 == 0:
            raise ValueError(f"canny_blur_px must be odd, got {self.canny_blur_px}")
        if self.canny_aperture not in (3, 5, 7):
            raise ValueError(f"canny_aperture must be 3, 5 or 7, got {self.canny_aperture}")
        if self.canny_low_threshold > self.canny_high_threshold:
            raise ValueError(
                f"canny_low_threshold {self.canny_low_threshold:g} is above "
                f"canny_high_threshold {self.canny_high_threshold:g}"
            )
        if self.floor_margin_mm >= self.band_height_mm:
            raise ValueError(
                f"floor_margin_mm {self.floor_margin_mm} must be below "
                f"band_height_mm {self.band_height_mm}"
            )
        if self.min_laser_dist_mm >= self.max_laser_dist_mm:
            raise ValueError(
                f"min_laser_dist_mm {self.min_laser_dist_mm} must be below "
                f"max_laser_dist_mm {self.max_laser_dist_mm}"
            )
        return self

    @property
    def kept_bearings(self) -> int:
        """How many laser bearings the colour map spreads over the image width."""
        return self.laser_left_deg + self.laser_right_deg + 1

    @property
    def leftmost_bearing(self) -> int:
        """The bearing at the image's left edge (laser index 0 is the robot's right)."""
        return AHEAD_BEARING + self.laser_left_deg

    @property
    def distance_step_mm(self) -> float:
        """The distance one step of RED stands for: the colour's quantisation."""
        return (self.max_laser_dist_mm - self.min_laser_dist_mm) / 255.0
