"""Pure pieces of the stereo scan: yaw, the bearing LUT, disparity <-> range, reducers."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from server.stereo.scan import (
    REDUCERS,
    ScanConfig,
    StereoScanError,
    bearing_columns,
    classify_ranges,
    column_yaw,
    consensus_window,
    disparity_to_range,
    range_to_disparity,
    reduce_window,
)


def test_yaw_sign_left_of_centre_is_positive() -> None:
    yaw = column_yaw([0, 319.5, 639], focal_px=500.0, cx=319.5)
    assert yaw[0] == pytest.approx(math.atan(319.5 / 500))
    assert yaw[1] == 0.0
    assert yaw[2] == pytest.approx(-math.atan(319.5 / 500))


@given(
    st.lists(st.floats(min_value=-1.2, max_value=1.2), min_size=1, max_size=50),
    st.floats(min_value=100.0, max_value=2000.0),
    st.floats(min_value=100.0, max_value=500.0),
)
def test_lut_is_nearest_column_by_yaw(angles: list[float], focal: float, cx: float) -> None:
    first, last = 40, 599
    lut = bearing_columns(angles, focal, cx, first, last)
    columns = np.arange(first, last + 1)
    yaw = column_yaw(columns, focal, cx)
    for angle, column in zip(angles, lut, strict=True):
        u = cx - focal * math.tan(angle)
        if first - 0.5 <= u <= last + 0.5:
            distances = np.abs(yaw - angle)
            assert distances[column - first] == pytest.approx(distances.min(), abs=1e-12)
        else:
            assert column == -1


def test_lut_out_of_view() -> None:
    lut = bearing_columns([-1.4, 0.0, 1.4], 500.0, 319.5, 84, 629)
    assert lut[0] == -1 and lut[2] == -1
    assert lut[1] in (319, 320)


def test_disparity_to_range_and_back() -> None:
    yaw = np.array([0.0, 0.5])
    d = np.array([[30.0, 30.0], [np.nan, 0.0], [-2.0, 10.0]])
    ranges = disparity_to_range(d, 500.0, 0.12, 0.0, yaw)
    assert ranges[0, 0] == pytest.approx(2.0)
    assert ranges[0, 1] == pytest.approx(2.0 / math.cos(0.5))  # horizontal range along the ray
    assert math.isnan(ranges[1, 0])
    assert ranges[1, 1] == math.inf and ranges[2, 0] == math.inf
    back = range_to_disparity(ranges[0], 500.0, 0.12, 0.0, yaw)
    np.testing.assert_allclose(back, [30.0, 30.0])
    with_doffs = disparity_to_range(np.array([[20.0]]), 500.0, 0.12, 10.0, np.array([0.0]))
    assert with_doffs[0, 0] == pytest.approx(2.0)


def _oracle(values: np.ndarray, method: str) -> np.ndarray:
    functions: dict[str, Callable[..., Any]] = {
        "max": np.nanmax,
        "min": np.nanmin,
        "mean": np.nanmean,
        "median": np.nanmedian,
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.asarray(functions[method](values, axis=0))


@pytest.mark.parametrize("method", REDUCERS)
@given(
    values=arrays(
        np.float64,
        st.tuples(st.integers(1, 9), st.integers(1, 20)),
        elements=st.one_of(st.floats(0.0, 10.0), st.just(math.nan)),
    )
)
def test_reducers_match_numpy(method: str, values: np.ndarray) -> None:
    np.testing.assert_allclose(reduce_window(values, method), _oracle(values, method))  # type: ignore[arg-type]


def test_reduce_known_values() -> None:
    window = np.array([[1.0, np.nan], [2.0, np.nan], [4.0, np.nan], [np.nan, np.nan]])
    assert reduce_window(window, "max")[0] == 4.0
    assert reduce_window(window, "min")[0] == 1.0
    assert reduce_window(window, "mean")[0] == pytest.approx(7 / 3)
    assert reduce_window(window, "median")[0] == 2.0
    assert math.isnan(reduce_window(window, "median")[1])
    with pytest.raises(StereoScanError, match="2-D"):
        reduce_window(np.zeros(3), "max")


def test_classify_rep117() -> None:
    candidates = np.array(
        [
            [1.0, 20.0, 0.05, np.nan, 20.0],
            [3.0, np.nan, np.nan, np.nan, 0.05],
            [np.nan, np.inf, np.nan, np.nan, np.nan],
        ]
    )
    out = classify_ranges(candidates, range_min=0.1, range_max=8.0, method="median")
    assert out[0] == 2.0
    assert out[1] == math.inf  # only matches beyond range_max: no return
    assert out[2] == -math.inf  # only nearer than range_min
    assert math.isnan(out[3])  # no match at all: invalid
    assert out[4] == math.inf  # far wins over near when nothing is plausible


def test_consensus_drops_outliers_and_unsupported_columns() -> None:
    window = np.array([[10.0, 10.0], [10.5, np.nan], [30.0, np.nan], [9.5, np.nan], [10.0, 5.0]])
    kept = consensus_window(window, consensus_px=1.0, min_support=3)
    assert np.isnan(kept[2, 0]) and np.count_nonzero(~np.isnan(kept[:, 0])) == 4
    assert np.isnan(kept[:, 1]).all()  # two values, neither with support 3
    np.testing.assert_array_equal(consensus_window(window, math.inf, 1), window)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"method": "mode"}, "scan method"),
        ({"matcher": "gc"}, "matcher"),
        ({"block_size": 20}, "odd"),
        ({"num_disparities": 40}, "multiple of 16"),
        ({"search_range": 8}, "odd"),
        ({"min_support": 10}, "min_support"),
        ({"range_min": 9.0}, "range_min"),
        ({"angle_increment": 0.0}, "window"),
    ],
)
def test_config_errors(changes: dict[str, object], message: str) -> None:
    with pytest.raises(StereoScanError, match=message):
        ScanConfig(**changes)  # type: ignore[arg-type]
