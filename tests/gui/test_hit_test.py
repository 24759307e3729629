"""Pure hit-testing: a pick radius in screen pixels at any zoom, rubber-band selection, nudges."""

import numpy as np
import pytest

from gui.hit_test import PICK_RADIUS_PX, nudge_delta, pick_point, points_in_rect


@pytest.mark.parametrize("zoom", [0.25, 1.0, 4.0])
def test_pick_radius_is_in_screen_pixels(zoom):
    pts = np.array([[100.0, 100.0], [np.nan, np.nan], [300.0, 100.0]])
    just_in = (PICK_RADIUS_PX - 0.5) / zoom
    just_out = (PICK_RADIUS_PX + 0.5) / zoom
    assert pick_point(pts, (100.0 + just_in, 100.0), scale=zoom) == 0
    assert pick_point(pts, (100.0, 100.0 + just_out), scale=zoom) is None


def test_pick_takes_the_nearest_and_ignores_missing_points():
    pts = np.array([[0.0, 0.0], [4.0, 0.0], [np.nan, np.nan]])
    assert pick_point(pts, (3.0, 0.0), scale=1.0) == 1
    assert pick_point(np.full((3, 2), np.nan), (0.0, 0.0), scale=1.0) is None


def test_points_in_rect_any_corner_order():
    pts = np.array([[1.0, 1.0], [5.0, 5.0], [np.nan, np.nan], [2.0, 9.0]])
    assert points_in_rect(pts, (6.0, 0.0), (0.0, 6.0)) == [0, 1]


def test_nudges():
    assert nudge_delta("left") == (-1.0, 0.0)
    assert nudge_delta("down", fast=True) == (0.0, 10.0)
