"""Laser-on-video fusion (thesis 4.3-4.5): pure ``ndarray -> ndarray`` functions."""

from client.fusion.colormap import (
    LaserColourMap,
    distance_to_red,
    laser_colour_map,
    red_to_distance,
    red_to_green,
    render_colour_map,
)
from client.fusion.edges import detect_edges
from client.fusion.frame import FusedFrame, fuse_stereo
from client.fusion.options import Eye, FusionOptions, Mode
from client.fusion.overlay import (
    FusedEye,
    ObstacleGroup,
    ObstacleLine,
    fuse_eye,
)
from client.fusion.stereo import anaglyph, show_eyes, side_by_side
from protocol.image import split_stereo

__all__ = [
    "Eye",
    "FusedEye",
    "FusedFrame",
    "FusionOptions",
    "LaserColourMap",
    "Mode",
    "ObstacleGroup",
    "ObstacleLine",
    "anaglyph",
    "detect_edges",
    "distance_to_red",
    "fuse_eye",
    "fuse_stereo",
    "laser_colour_map",
    "red_to_distance",
    "red_to_green",
    "render_colour_map",
    "show_eyes",
    "side_by_side",
    "split_stereo",
]
