"""The server's images: the laser map's orientation and its ring labels."""

from __future__ import annotations

import numpy as np

from protocol.headers import LASER_SAMPLES, NO_RETURN, LaserData
from server import images


def test_the_laser_map_draws_bearing_0_right_and_90_ahead() -> None:
    samples = [NO_RETURN] * LASER_SAMPLES
    samples[0] = samples[90] = 4000
    picture = images.laser_map(LaserData(tuple(samples)), 400, 200)
    red = np.argwhere(np.all(picture == (0, 0, 255), axis=2))
    # robot at bottom centre (200, 198); 4 m is half the map's 8.183 m radius (~98 px)
    right = red[(red[:, 0] > 190)]
    ahead = red[(red[:, 1] > 195) & (red[:, 1] < 205)]
    assert right.size and right[:, 1].min() > 290, "bearing 0 is the robot's right"
    assert ahead.size and ahead[:, 0].max() < 110, "bearing 90 is straight ahead (up)"


def test_the_range_rings_are_labelled_in_metres() -> None:
    width, height = 640, 480
    picture = images.laser_map(LaserData((8191,) * 181), width, height)
    metre_px = min(width / 2.0, float(height - 4)) / images.MAP_RANGE_MM * 1000
    labels = images.ring_labels(metre_px)
    assert [text for _, text in labels] == [f"{m} m" for m in range(1, 9)]
    centre_x, baseline = width // 2, height - 2
    for metres, _ in labels:
        # the label sits just inside its ring, right of the robot: the only bright grey there
        ring_x = centre_x + round(metres * metre_px)
        box = picture[baseline - 14 : baseline - 2, ring_x - 24 : ring_x - 2]
        assert (box.min(axis=2) > 120).sum() > 10, metres
    assert images.ring_labels(10.0) == [(4, "4 m"), (8, "8 m")]  # crowded: every other ring
    assert images.ring_labels(1.0) == []
