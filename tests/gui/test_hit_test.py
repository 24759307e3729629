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


def test_labels_go_where_they_cover_nothing_else_or_nowhere():
    """gui.label_layout by hand: two markers 4 px apart, labels 14 × 12, markers of radius 4, a gap of 2."""
    from gui.label_layout import place_labels

    centres = np.array([[100.0, 100.0], [104.0, 100.0], [300.0, 300.0], [np.nan, np.nan]])
    sizes = np.full((4, 2), [14.0, 12.0])
    out = place_labels(centres, sizes, marker_radius=4.0)
    # 0: its upper right (x 106…120) covers marker 1 (x 100…108): upper left, x 80…94, y 88…100
    assert out[0] == (-20.0, -12.0)
    assert out[1] == (6.0, -12.0) and out[2] == (6.0, -12.0)  # free: the upper right
    assert out[3] is None  # no position, no label
    row = np.array([[100.0 + 6 * k, 100.0] for k in range(10)])  # a lid: markers 6 px apart, labels 14 wide
    size = np.full((10, 2), [14.0, 12.0])
    alone = place_labels(row, size, marker_radius=4.0, order=[5])
    assert alone[5] == (-7.0, -18.0)  # the corners touch the neighbours' markers: above it
    everyone = place_labels(row, size, marker_radius=4.0)
    rects = [(x + dx, y + dy, x + dx + 14, y + dy + 12) for (x, y), p in zip(row, everyone) if p for dx, dy in [p]]
    assert 2 <= len(rects) < 10  # some wait for a closer zoom …
    for a in rects:  # … and those shown overlap neither each other nor a marker
        assert not any(a != b and a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3] for b in rects)
        assert not any(a[0] < x + 4 and x - 4 < a[2] and a[1] < y + 4 and y - 4 < a[3] for x, y in row)
