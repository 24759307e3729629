"""The synthesis view zooms and pans like the labelling canvas (issue 22 #2): the wheel at the cursor, a drag, the
zoom buttons and keys (whole photo, face, mouth, eyes, 100 %, 200 %), a before/after split at any zoom; the preview
stays live, rendering what is shown."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QPoint, QPointF, Qt

import resources
from engine.expressions.regions import region_points
from engine.files.imageio import read_image
from engine.shapes.scheme import load_scheme
from engine.warping.synthesis import SynthesisSession
from gui.synthesis_view import SynthesisView
from tests.gui.widgets import drag, wheel


@pytest.fixture
def view(qtbot):
    """Einstein (817×1024, a small face in a large photo) at happy 1, the bundled expression model."""
    v = SynthesisView()
    qtbot.addWidget(v)
    v.resize(1100, 700)
    v.show()
    qtbot.waitExposed(v)
    v.open_photo(resources.path("samples", "einstein.jpg"), resources.path("samples", "einstein.pts"),
                 source="neutral")
    v.set_strengths({"happy": 1.0})
    v.wait_for_preview()
    yield v
    v.close()


def region(view, name: str) -> np.ndarray:
    """The points of a region, as the photo has them and as the frame shows them (n, 2)."""
    idx = region_points(load_scheme(view.preview.model.scheme))[name]
    return np.vstack([view.shape[idx], view.frame.result.target_shape[idx]])


def on_screen(view, pts: np.ndarray) -> np.ndarray:
    """Viewport positions (n, 2) of photo points."""
    return np.array([(q.x(), q.y()) for q in (view.canvas.image_to_widget(*p) for p in pts)])


def span_in_view(view, pts: np.ndarray) -> tuple[bool, float]:
    """(whether all ``pts`` are inside the viewport, the larger share of its width / height they span)."""
    vp = view.canvas.viewport()
    xy = on_screen(view, pts)
    inside = bool((xy >= 0).all() and (xy[:, 0] <= vp.width()).all() and (xy[:, 1] <= vp.height()).all())
    size = xy.max(axis=0) - xy.min(axis=0)
    return inside, float(max(size[0] / vp.width(), size[1] / vp.height()))


def assert_live(view) -> None:
    """The frame shown is the engine's render of exactly the part of the photo shown, at the resolution shown
    (never finer than the photo)."""
    frame = view.wait_for_preview()
    v = frame.result.view
    assert v == view.preview_view() and v is not None
    (x0, y0, x1, y1), s = view.canvas.visible_region(view.image.shape[1::-1])
    assert v.region == (x0, y0, x1, y1) and v.scale == pytest.approx(min(s, 1.0))
    p = frame.params
    session = SynthesisSession(view.image, view.shape, view.preview.model, source=p.source, mode=p.mode,
                               kernel=p.kernel)
    assert np.array_equal(frame.result.image, session.render(p.targets(), exact=False, view=v).image)


def test_a_new_photo_is_framed_on_its_face_filling_the_view(view):
    """The walkthrough found "Zoom to face" leaving the face at about 40 % of the view."""
    inside, span = span_in_view(view, view.shape)
    assert inside and span >= 0.65
    assert view.canvas.zoom > 1.5 * min(view.canvas.viewport().width() / 817, view.canvas.viewport().height() / 1024)
    assert_live(view)


def test_the_wheel_zooms_at_the_cursor_and_a_drag_pans_with_the_preview_live(view, qtbot, tmp_path):
    canvas = view.canvas
    mouth = region(view, "mouth").mean(axis=0)
    at = canvas.image_to_widget(*mouth).toPoint()
    under = canvas.widget_to_image(QPointF(at))
    z0 = canvas.zoom
    wheel(canvas.viewport(), at, 2)  # two notches in
    assert canvas.zoom == pytest.approx(z0 * 1.0015 ** 240)
    assert np.allclose(canvas.widget_to_image(QPointF(at)), under, atol=1.0 / canvas.zoom + 1e-6)
    assert view.zoom_label.text() == f"{100 * canvas.zoom:.0f} %"
    assert_live(view)
    wheel(canvas.viewport(), at, -2)  # and back out
    assert canvas.zoom == pytest.approx(z0)

    start, end = QPoint(400, 300), QPoint(520, 240)
    grabbed = canvas.widget_to_image(QPointF(start))
    drag(qtbot, canvas.viewport(), start, end)  # a left drag pans (nothing else to drag on the preview)
    assert canvas.zoom == pytest.approx(z0)
    assert np.allclose(canvas.widget_to_image(QPointF(end)), grabbed, atol=1.0 / canvas.zoom + 1e-6)
    assert_live(view)
    assert canvas.grab().save(str(tmp_path / "synthesis-zoom-wheel.png"))


@pytest.mark.parametrize("key, name, parts, fill", [(Qt.Key.Key_M, "mouth", ("mouth",), 0.4),
                                                     (Qt.Key.Key_E, "eyes", ("eyes", "brows"), 0.7)])
def test_mouth_and_eyes_zooms_frame_the_part_as_asked_and_as_shown(view, qtbot, tmp_path, key, name, parts, fill):
    qtbot.keyClick(view, key)
    pts = np.vstack([region(view, p) for p in parts])
    inside, span = span_in_view(view, pts)
    assert inside and span >= fill
    z = view.canvas.zoom
    assert_live(view)
    view.resize(900, 800)  # the framing is kept as the window resizes
    qtbot.waitUntil(lambda: view.canvas.zoom != z)
    assert span_in_view(view, pts)[0]
    assert_live(view)
    view.canvas.grab().save(str(tmp_path / f"synthesis-zoom-{name}.png"))


def test_zoom_buttons_and_keys_set_the_scale(view, qtbot):
    canvas = view.canvas
    qtbot.mouseClick(view.zoom_buttons["200%"], Qt.MouseButton.LeftButton)
    assert canvas.zoom == pytest.approx(2.0) and view.zoom_label.text() == "200 %"
    assert_live(view)  # rendered at the photo's own resolution (scale 1), drawn as blocks
    qtbot.keyClick(view, Qt.Key.Key_1)
    assert canvas.zoom == pytest.approx(1.0)
    qtbot.keyClick(view, Qt.Key.Key_F)  # the whole photo, touching two sides of the view
    vp = canvas.viewport()
    assert canvas.zoom == pytest.approx(min(vp.width() / 817, vp.height() / 1024), rel=0.01)  # Qt's 2 px margin
    assert span_in_view(view, np.array([[0, 0], [817, 1024]]))[0]
    assert view.wait_for_preview().result.view.scale == pytest.approx(canvas.zoom)
    qtbot.keyClick(view, Qt.Key.Key_Z)
    assert span_in_view(view, view.shape)[1] >= 0.65


def test_the_split_shows_the_original_left_of_a_divider_at_any_zoom(view, qtbot, tmp_path):
    qtbot.keyClick(view, Qt.Key.Key_M)
    view.wait_for_preview()
    qtbot.keyClick(view, Qt.Key.Key_S)
    assert view.canvas.split == 0.5 and view.split_box.isChecked()
    photo = read_image(resources.path("samples", "einstein.jpg"))
    if photo.ndim == 2:
        photo = np.repeat(photo[..., None], 3, axis=2)

    def row_errors(split: float) -> tuple[float, float, float]:
        """Along the mouth's row, the median colour error of the screen against the photo left of the divider,
        against the frame right of it, and of the frame against the photo there (that the test can tell them
        apart)."""
        frame = view.wait_for_preview()
        (x0, y0, _, _), s = frame.result.view.region, frame.result.view.scale
        shot = view.canvas.viewport().grab().toImage()
        y = int(view.canvas.image_to_widget(*region(view, "mouth").mean(axis=0)).y())
        x_div = split * view.canvas.viewport().width()
        left, right, differ = [], [], []
        for x in range(0, view.canvas.viewport().width(), 3):
            if abs(x - x_div) < 12:
                continue
            c = shot.pixelColor(x, y)
            seen = np.array([c.blue(), c.green(), c.red()], int)
            ix, iy = (int(np.floor(v + 0.5)) for v in view.canvas.widget_to_image(QPointF(x + 0.5, y + 0.5)))
            original = photo[iy, ix].astype(int)
            if x < x_div:
                left.append(np.abs(seen - original).max())
            else:
                shown = frame.result.image[int((iy - y0) * s), int((ix - x0) * s)].astype(int)
                right.append(np.abs(seen - shown).max())
                differ.append(np.abs(shown - original).max())
        return float(np.median(left)), float(np.median(right)), float(np.median(differ))

    left, right, differ = row_errors(0.5)
    assert left <= 1 and right <= 1 and differ >= 4
    vp = view.canvas.viewport()
    visible = view.canvas.visible_rect()
    drag(qtbot, vp, QPoint(vp.width() // 2 + 3, vp.height() // 3), QPoint(vp.width() // 4, vp.height() // 3))
    assert view.canvas.split == pytest.approx((vp.width() // 4) / vp.width(), abs=1e-3)
    assert view.canvas.visible_rect() == visible  # dragging the divider does not pan
    left, right, differ = row_errors(view.canvas.split)
    assert left <= 1 and right <= 1 and differ >= 4
    view.canvas.grab().save(str(tmp_path / "synthesis-zoom-split.png"))
    qtbot.keyPress(view, Qt.Key.Key_Space)  # Before at this zoom: the original everywhere, the framing kept
    assert view.canvas.image() is view._original and view.canvas.visible_rect() == visible
    qtbot.keyRelease(view, Qt.Key.Key_Space)
    qtbot.mouseClick(view.split_box, Qt.MouseButton.LeftButton, pos=QPoint(8, view.split_box.height() // 2))
    assert view.canvas.split is None and not view.split_box.isChecked()


def _screen_rgb(grab, pos) -> tuple[int, int, int]:
    c = grab.pixelColor(int(round(pos.x())), int(round(pos.y())))
    return c.red(), c.green(), c.blue()


def _pixel_checks(canvas, grab, image_rgb: np.ndarray, xy: np.ndarray, zoom: float) -> tuple[int, int]:
    """(screen samples that show the picture's own pixel, samples taken): at each integer landmark position and a
    third of a pixel around it, the screen shows exactly that pixel's colour (nearest neighbour, pixel centred on
    its coordinates); a quarter-block beyond the pixel's edge shows the neighbour, never a blend."""
    ok = n = 0
    h, w = image_rgb.shape[:2]
    for x, y in np.round(xy).astype(int):
        if not (1 <= x < w - 1 and 1 <= y < h - 1):
            continue
        for dx, dy in ((0, 0), (0.33, 0.33), (-0.33, -0.33), (0.33, -0.33), (-0.33, 0.33)):
            pos = canvas.image_to_widget(x + dx, y + dy) if hasattr(canvas, "image_to_widget") else \
                canvas.viewport_pos((x + dx, y + dy))
            n += 1
            ok += _screen_rgb(grab, pos) == tuple(int(v) for v in image_rgb[y, x])
    return ok, n


@pytest.mark.parametrize("part", ["mouth", "eyes"])
def test_very_high_zoom_on_a_small_face_shows_crisp_pixels_under_their_landmarks(qtbot, helen_test, part):
    """A helen-test crop (a mouth ~50 px wide) zoomed to its mouth or eyes and then to the highest zoom: every
    photo pixel is a uniform block (nearest neighbour from 200 % on) and each landmark sits at the centre of the
    pixel its coordinates name (0-based pixel centres): drawn from the pixel's corner before, every point sat half
    a pixel up-left of it (20 screen px at 40×). The 'before' (original) photo is what is compared, exactly."""
    import os

    from engine.shapes.dataset import labelled_images
    from engine.shapes.shapes_io import read_landmarks
    from gui.zoom_view import MAX_ZOOM

    item = labelled_images(helen_test)[3]
    photo = read_image(item.image)
    assert photo.shape[0] <= 400  # a small face crop
    v = SynthesisView()
    qtbot.addWidget(v)
    v.resize(1000, 700)
    v.show()
    qtbot.waitExposed(v)
    v.open_photo(item.image, source="neutral")
    v.wait_for_preview()
    v.zoom_to(part)
    v.wait_for_preview()
    assert v.canvas.zoom > 3  # a 50 px mouth fills a ~700 px canvas
    pts = read_landmarks(item.landmarks)
    mouth = pts[48:60] if part == "mouth" else pts[36:48]
    centre = mouth.mean(axis=0)
    v.canvas.set_zoom(MAX_ZOOM, v.canvas.image_to_widget(*centre).toPoint())
    assert v.canvas.zoom == pytest.approx(MAX_ZOOM)
    v.set_before(True)
    grab = v.canvas.viewport().grab().toImage()
    rgb = photo[..., ::-1] if photo.ndim == 3 else np.repeat(photo[..., None], 3, axis=2)
    visible = [p for p in np.round(pts).astype(int)
               if v.canvas.viewport().rect().adjusted(30, 30, -30, -30).contains(v.canvas.image_to_widget(*p).toPoint())]
    assert visible, "no landmark in view"
    ok, n = _pixel_checks(v.canvas, grab, rgb, np.array(visible), v.canvas.zoom)
    assert ok == n, (ok, n)
    # And the landmark overlay is drawn there: the landmarks' ring centres on the pixel named.
    os.makedirs("/tmp/gui3", exist_ok=True)
    v.set_before(False)
    v.landmarks_box.setChecked(True)
    v.wait_for_preview()
    v.grab().save(f"/tmp/gui3/synthesis-{part}-{int(MAX_ZOOM)}x.png")
    label = v.zoom_label
    assert label.text() == f"{100 * MAX_ZOOM:.0f} %"
    assert label.width() >= label.fontMetrics().horizontalAdvance(label.text())  # "4000 %" whole
    v.canvas.set_zoom(8.0, v.canvas.image_to_widget(*centre).toPoint())
    v.wait_for_preview()
    v.grab().save(f"/tmp/gui3/synthesis-{part}-8x.png")
    v.close()
