"""The photo's own teeth told from its lips and tongue, relative to this photo's lips and skin: teeth are lighter and
much less red than the lips; a lit lip or tongue is light but as red as the lips; teeth in shadow are grey. Checked on
drawn mouths with known labels (also under a colour cast and blurred) and on helen-test faces labelled by eye."""

import cv2
import numpy as np
import pytest

from engine.warping.mouth import _teeth_mask

# CIELAB (L, a, b) of the drawn mouth's parts, near what helen-test photos show (3077501407_1, 3051471764_1: skin
# a ≈ 8–9, lips a ≈ 20, teeth a ≈ 0–10; the tongue's and the lips' highlights light but as red as the lips).
SKIN = (70.0, 12.0, 18.0)
LIPS = (52.0, 30.0, 12.0)
TEETH = (86.0, 2.0, 12.0)
TEETH_SHADE = (58.0, 3.0, 8.0)  # the side teeth, in the cheeks' shadow: grey
CAVITY = (14.0, 8.0, 4.0)
TONGUE = (50.0, 30.0, 12.0)
HIGHLIGHT = (80.0, 29.0, 10.0)  # a lit spot on the tongue or the lower lip


def _lips_around(h, w, inside_colour):
    """(CIELAB float32 image, lips, inside): skin, an elliptic mouth's lips and its opening in ``inside_colour``."""
    lab = np.empty((h, w, 3), np.float32)
    lab[:] = SKIN
    lips = np.zeros((h, w), np.uint8)
    cv2.ellipse(lips, (w // 2, h // 2), (50, 20), 0, 0, 360, 1, -1)
    inside = np.zeros((h, w), np.uint8)
    cv2.ellipse(inside, (w // 2, h // 2), (42, 12), 0, 0, 360, 1, -1)
    lab[lips > 0] = LIPS
    lab[inside > 0] = inside_colour
    return lab, lips, inside


def _photographed(lab, lips, inside, labels, seed):
    """(BGR uint8 image, inside, lip_px, skin_px, labels) of a drawn CIELAB mouth with grain added (``seed``)."""
    rng = np.random.default_rng(seed)
    lab[..., 0] += rng.normal(0, 1.5, lab.shape[:2])  # grain
    image = np.clip(cv2.cvtColor(lab, cv2.COLOR_LAB2BGR) * 255, 0, 255).astype(np.uint8)
    near = cv2.distanceTransform((lips == 0).astype(np.uint8), cv2.DIST_L2, 3)
    return image, inside > 0, (lips > 0) & (inside == 0), (near >= 2) & (near <= 20), labels


def _drawn_mouth(h=60, w=120):
    """(BGR uint8 image, inside, lip_px, skin_px, labels): a mouth with an upper row of teeth (its side teeth in
    shadow), a dark cavity, a tongue with lit spots and a lit spot on the lower lip inside the opening.
    ``labels``: 1 teeth, 2 tongue or lip highlight, 0 the rest."""
    lab, lips, inside = _lips_around(h, w, CAVITY)
    labels = np.zeros((h, w), np.uint8)
    ys, xs = np.mgrid[0:h, 0:w]
    teeth = (inside > 0) & (ys < h // 2 - 1)
    for x0 in range(w // 2 - 40, w // 2 + 40, 8):  # teeth 7 px wide with dark gaps
        col = teeth & (xs >= x0) & (xs < x0 + 7)
        lab[col] = TEETH if abs(x0 + 3 - w // 2) < 26 else TEETH_SHADE
        labels[col] = 1
    tongue = np.zeros((h, w), np.uint8)
    cv2.ellipse(tongue, (w // 2, h // 2 + 9), (24, 7), 0, 0, 360, 1, -1)
    tongue = (tongue > 0) & (inside > 0)
    lab[tongue] = TONGUE
    for cx, cy, r in ((w // 2 - 8, h // 2 + 6, 2), (w // 2 + 10, h // 2 + 8, 3), (w // 2 + 30, h // 2 + 9, 2)):
        spot = ((xs - cx) ** 2 + (ys - cy) ** 2 <= r * r) & (inside > 0)
        lab[spot] = HIGHLIGHT
        labels[spot] = 2
    return _photographed(lab, lips, inside, labels, seed=3)


def _tongue_out(h=60, w=120):
    """(BGR uint8 image, inside, lip_px, skin_px, labels): an opening filled by a tongue with lit spots on it (as
    light over the lips as helen-test's, +10–14 L, and as red), no teeth (3156458544_1); labels as above."""
    lab, lips, inside = _lips_around(h, w, TONGUE)
    ys, xs = np.mgrid[0:h, 0:w]
    labels = np.zeros((h, w), np.uint8)
    for cx, cy, r in ((w // 2 - 20, h // 2 - 2, 3), (w // 2 - 4, h // 2 + 2, 3), (w // 2 + 10, h // 2 - 3, 2)):
        spot = ((xs - cx) ** 2 + (ys - cy) ** 2 <= r * r) & (inside > 0)
        lab[spot] = (LIPS[0] + 13, LIPS[1], LIPS[2] + 3)
        labels[spot] = 2
    return _photographed(lab, lips, inside, labels, seed=4)


def _cast(image):
    """A warm colour cast: the channels scaled (blue, green down; none pushed past white: a clipped channel is lost
    to any balance)."""
    return np.clip(image.astype(np.float32) * np.array([0.7, 0.88, 1.0]), 0, 255).astype(np.uint8)


def _blurred(image):
    return cv2.GaussianBlur(image, (0, 0), 1.2)


@pytest.mark.parametrize("scene", ["teeth", "tongue"])
@pytest.mark.parametrize("variant", ["plain", "cast", "blurred", "cast+blurred"])
def test_drawn_teeth_are_found_and_lit_lips_and_tongue_are_not(scene, variant):
    """The drawn teeth (lit and shadowed) are found and no lit spot of the tongue or lip is taken for a tooth — with
    a colour cast and blurred too (before: 38 % of the spots in the drawn row's mouth, 38–51 % of them on the
    tongue, plain, cast or blurred). Under the cast the shadowed side teeth are partly lost (73 % of the row found,
    as before: the shadow's criterion reads absolute chroma)."""
    image, inside, lip_px, skin_px, labels = _drawn_mouth() if scene == "teeth" else _tongue_out()
    if "cast" in variant:
        image = _cast(image)
    if "blurred" in variant:
        image = _blurred(image)
    teeth, _ = _teeth_mask(image.astype(np.float32), inside, lip_px, skin_px)
    ring = cv2.dilate((labels == 1).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0  # a blurred edge counts
    if scene == "teeth":
        assert teeth[labels == 1].mean() >= (0.7 if "cast" in variant else 0.8)  # the row, shadowed side teeth too
    assert not teeth[labels == 2].any()  # no lit spot of lip or tongue
    assert (teeth & ~ring).sum() <= 0.03 * (labels == 1).sum()  # nothing else


def test_a_grey_photo_without_a_colour_reference_still_finds_its_teeth():
    """A grey photo gives no redness to read: lightness alone tells the teeth (the row is found; nothing is ruled
    out for a hue it does not have)."""
    image, inside, lip_px, skin_px, labels = _drawn_mouth()
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)[..., None].astype(np.float32)
    teeth, thr = _teeth_mask(grey, inside, lip_px, skin_px)
    assert thr[4][1] == 0.0  # no redness step in a grey photo
    assert teeth[labels == 1].mean() >= 0.8


def _mouth(name):
    from tests.engine.test_mouth_inside import _helen

    return _helen(name).mouth


def _seam_x(m, mask):
    """The seam-frame x (0 at one corner, 1 at the other) of a mask's pixels over the mouth's box."""
    ys, xs = np.nonzero(mask)
    q = m.seam.local(np.column_stack([xs + m.box[0], ys + m.box[1]]).astype(float))
    return q[:, 0] / m.seam.length


# helen-test faces whose lips or tongue the segmentation took for teeth, labelled by eye on 5× crops of the mouth:
#   3051471764_1  lips pressed together (an opening only by the landmarks), a pale lit band of the lower lip read as
#                 a 101 px upper row; it shows no teeth at all;
#   3156458544_1  a child's tongue out, 3 specular spots on it read as teeth; no teeth show;
#   3077501407_1  a tongue out between the teeth, 2 lit spots on it read as teeth (on the middle of the mouth); the
#                 only teeth it shows are at its right end (seam x > 0.75);
#   2980607773_1  a grey photo: its light lower lip read as a 130 px lower row, joined to the upper teeth by lightness;
#                 it shows the upper row only;
#   323855036_4   a grey photo: the light edge of the lower lip read as a lower row under the upper teeth; upper only.
@pytest.mark.parametrize("name", ["3051471764_1", "3156458544_1"])
def test_lit_lips_and_tongue_are_not_teeth(name):
    """Before: 101 and 15 px of teeth."""
    m = _mouth(name)
    assert not m.seen_upper.any() and not m.seen_lower.any()


def test_a_tongue_between_the_teeth_keeps_only_the_teeth():
    m = _mouth("3077501407_1")
    teeth = m.seen_upper | m.seen_lower
    assert teeth.sum() >= 15  # the tooth at the right end is kept …
    assert _seam_x(m, teeth).min() > 0.75  # … and nothing on the tongue


@pytest.mark.parametrize("name, upper", [("2980607773_1", 200), ("323855036_4", 80)])
def test_a_grey_photos_light_lower_lip_is_no_row_of_teeth(name, upper):
    m = _mouth(name)
    assert not m.seen_lower.any()
    assert m.seen_upper.sum() >= upper  # its upper row stays


# ... and faces whose teeth must stay (looked at on the same crops): lit upper rows, a lower row in shadow, grey
# side teeth, a colour-cast photo, a grey photo's real lower teeth.
@pytest.mark.parametrize("name, upper, lower", [
    ("297461011_1", 200, 0),  # a smile, yellowish teeth under brownish lips
    ("3057639344_1", 250, 0),  # lips no redder than the skin (a ≈ 25 both): redness must not rule out the teeth
    ("3210193974_1", 200, 100),  # both rows, the lower one in the shadow of the upper
    ("2973812613_1", 100, 30),  # a red-cast photo, its lower row grey in shadow
    ("2982058191_1", 500, 150),  # a grey photo with both rows
])
def test_real_teeth_stay(name, upper, lower):
    m = _mouth(name)
    assert m.seen_upper.sum() >= upper and m.seen_lower.sum() >= lower
