"""The two algorithms that fit an :class:`~engine.fitting.asm.ActiveShapeModel` from one start (menpofit-style: the
model is data, fitters act), and what they measure on the photo.

Both share one small contract — ``fit_from_shape`` (the whole search from a rough start), ``fit_from_bb`` (from a face
box, through the model's learnt box → start map) and ``refine`` (only the finest level / last stage: the GUI after a
drag) — and return a :class:`~engine.fitting.fit_result.FitResult` with every step:

- :class:`SdmFitter`: the trained cascade of regressions on HOG-like descriptors (the default);
- :class:`ClassicFitter`: Cootes 1995's multi-resolution grey-level profile search.

Each searches the face's neighbourhood resized once to the normalised face frame's scale (:func:`local_view`,
:mod:`engine.fitting.frame`), so the cost does not depend on the photo's size. Detection, the choice between starts,
retries and confidence are :class:`engine.fitting.asm_fitting.AsmFitter`'s.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Mapping

import cv2
import numpy as np

from engine.errors import FitError
from engine.files.imageio import to_grey_float
from engine.fitting.asm import PIN_PRIOR, PIN_WEIGHT, ActiveShapeModel, constrain_shapes, on_contour
from engine.fitting.fit_result import FitResult, FitStep
from engine.fitting.frame import FRAME_WARP_SCALE
from engine.fitting.profiles import profile_windows, profiles_at, tangents
from engine.shapes.procrustes import SimilarityTransform
from engine.shapes.scheme import load_scheme
from engine.shapes.validation import check_in_image, check_shape

METHODS = ("sdm", "classic")
DEFAULT_METHOD = "sdm"
#: Classic search: offsets searched each side of a point per iteration (frame pixels at that level), and the most
#: iterations per level.
N_SEARCH = 3
MAX_ITER = 6
#: A classic level has converged when this fraction of points found their best match within the central half of
#: the search.
CONVERGED_FRACTION = 0.9

Pins = tuple[np.ndarray, np.ndarray]  # (indices, (k, 2) image pixels)

def prepare_image(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The photo as an array and its float32 grey version, or :class:`FitError` for anything else.

    Parameters
    ----------
    image : array_like, shape (H, W) or (H, W, C)
        The photo.

    Returns
    -------
    image : ndarray
        The photo as an array.
    grey : ndarray of float32, shape (H, W)
        Its grey levels (the photo itself when it is already float32 grey).

    Raises
    ------
    FitError
        Not a non-empty 2-D or 3-D array.
    """
    image = np.asarray(image)
    if image.ndim not in (2, 3) or image.size == 0:
        raise FitError(f"expected a grey or colour image, got an array of shape {image.shape}")
    grey = image if image.dtype == np.float32 and image.ndim == 2 else to_grey_float(image)
    return image, grey


def local_view(frame, grey: np.ndarray, shape: np.ndarray) -> tuple[np.ndarray, SimilarityTransform]:
    """The photo around ``shape`` (a face-size margin each side) area-resized to the frame's scale when the face is
    larger than the frame, and the image → view transform (0-based pixel centres); else the photo itself.

    Parameters
    ----------
    frame : FaceFrame
        The model's face frame.
    grey : ndarray, shape (H, W)
        The photo's grey levels.
    shape : ndarray, shape (n_points, 2)
        The face's landmarks, pixels.

    Returns
    -------
    view : ndarray
        The (possibly reduced) crop, or ``grey`` itself.
    to_view : SimilarityTransform
        Image → view pixels (the identity for the photo itself).
    """
    f = frame.to_frame(shape).scale
    if f >= FRAME_WARP_SCALE:
        return grey, SimilarityTransform()
    lo, hi = shape.min(axis=0), shape.max(axis=0)
    pad = float((hi - lo).max())
    h, w = grey.shape[:2]
    x0, y0 = (max(0, int(np.floor(v - pad))) for v in lo)
    x1, y1 = min(w, int(np.ceil(hi[0] + pad)) + 1), min(h, int(np.ceil(hi[1] + pad)) + 1)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return grey, SimilarityTransform()
    small = cv2.resize(grey[y0:y1, x0:x1], None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    # view ← image: u + ½ = (x − x0 + ½)·f  (cv2.resize with fx = fy = f samples exactly so)
    return small, SimilarityTransform(f, 0.0, (f * (0.5 - x0) - 0.5, f * (0.5 - y0) - 0.5))


def texture(frame, grey: np.ndarray, shape: np.ndarray, view=None) -> float:
    """Mean grey-level gradient magnitude (per frame pixel) inside the shape's box, the photo seen in the frame
    (``view``: :func:`local_view`'s result for ``shape`` when the caller has it).

    Parameters
    ----------
    frame : FaceFrame
        The model's face frame.
    grey : ndarray, shape (H, W)
        The photo's grey levels.
    shape : ndarray, shape (n_points, 2)
        The fitted landmarks, pixels.
    view : (ndarray, SimilarityTransform), optional
        :func:`local_view`'s result for ``shape``; None computes it.

    Returns
    -------
    float
        The mean gradient magnitude; 0.0 when the box covers under 3 × 3 frame pixels.
    """
    small, to_small = local_view(frame, grey, shape) if view is None else view
    pts = to_small(shape)
    t = frame.to_frame(pts)
    img = frame.warp(small, t)
    lo, hi = np.floor(t(pts).min(axis=0)).astype(int), np.ceil(t(pts).max(axis=0)).astype(int)
    h, w = img.shape
    patch = img[max(0, lo[1]):min(h, hi[1]), max(0, lo[0]):min(w, hi[0])]
    if patch.shape[0] < 3 or patch.shape[1] < 3:
        return 0.0
    gy, gx = np.gradient(patch.astype(np.float64))
    return float(np.hypot(gx, gy).mean())


def _exact(shape: np.ndarray, pins) -> np.ndarray:
    """``shape`` with the pinned points put back exactly (the round trip through the view rounds them)."""
    if pins is not None:
        shape[pins[0]] = pins[1]
    return shape


def profile_quality(model: ActiveShapeModel, grey: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """Per-point profile distance at the finest level (squared Mahalanobis / profile length; lower = better).

    Parameters
    ----------
    model : ActiveShapeModel
        The model whose profile models are used.
    grey : ndarray, shape (H, W)
        The photo's grey levels.
    shape : ndarray, shape (n_points, 2)
        Landmarks, pixels.

    Returns
    -------
    ndarray, shape (n_points,)
        The normal profile's distance (points off contours: the mean of the normal's and the tangent's).
    """
    sch = load_scheme(model.scheme)
    t = model.frame.to_frame(shape)
    img = model.frame.warp(grey, t)
    pts = t(shape)
    normals = sch.normals(pts)
    m = model.profiles.half_length
    q = model.profiles.cost(0, profiles_at(img, pts, normals, m)[:, None, :], 0)[:, 0]
    free = ~on_contour(sch)
    q[free] = 0.5 * (q[free] + model.profiles.cost(0, profiles_at(img, pts, tangents(normals), m)[:, None, :],
                                                    1)[free, 0])
    return q / (2 * m + 1)


class _Algorithm:
    """What both algorithms share: pins, the PDM constraint, steps, the ``fit_from_…`` entry points."""

    method = ""

    def __init__(self, model: ActiveShapeModel):
        self.model = model

    # -------------------------------------------------------------------------------------------- public
    def fit_from_shape(self, image: np.ndarray, shape: np.ndarray, *,
                       pinned: Mapping[int, tuple[float, float]] | None = None) -> FitResult:
        """The whole search (every level / stage) from a rough start ``shape`` (image pixels; 68 points are
        derived to the model's scheme); ``pinned`` points stay exactly where given, the rest follows the model."""
        return self._run(image, shape, pinned, last_only=False)

    def refine(self, image: np.ndarray, shape: np.ndarray, *,
               pinned: Mapping[int, tuple[float, float]] | None = None) -> FitResult:
        """Only the finest level (classic) or the last stage (sdm) from a (nearly) fitted ``shape``: what the GUI
        runs after a drag (the whole search from a fitted shape pulled it away: 4.6 → 5.7 % on the hold-out)."""
        return self._run(image, shape, pinned, last_only=True)

    def fit_from_bb(self, image: np.ndarray, box, *, angle: float = 0.0, detector: str = "user",
                    pinned: Mapping[int, tuple[float, float]] | None = None) -> FitResult:
        """The whole search from a face box ``(x, y, w, h)`` turned by ``angle``, through the model's box → start
        map for ``detector``'s boxes (``"user"``: the default detector's)."""
        start = self.model.starts.from_box(self.model.frame, box, angle, detector)
        return self._run(image, start, pinned, last_only=False)

    # -------------------------------------------------------------------------------------------- internals
    def _run(self, image, shape, pinned, *, last_only: bool, grey=None) -> FitResult:
        if grey is None:
            image, grey = prepare_image(image)
        start = self._start_shape(shape)
        check_in_image(start, np.shape(image), "the start shape (from the box or shape given)")
        pins = self._pins(pinned)
        if pins is not None:
            start[pins[0]] = pins[1]
        # The search runs on the face's neighbourhood resized once to the frame's scale (every stage's warp would
        # otherwise crop and area-resize the photo again: 14 resizes of a 1 MP photo per fit).
        small, to_small = local_view(self.model.frame, grey, start)
        back = to_small.inverse()
        local_pins = None if pins is None else (pins[0], to_small(pins[1]))
        shape, history, converged = self._search(small, to_small(start), local_pins, last_only)
        history = [replace(h, shape=_exact(back(h.shape), pins)) for h in history]
        history[0] = replace(history[0], shape=start.copy())  # the start exactly, not its round trip
        return FitResult(_exact(back(shape), pins), profile_quality(self.model, small, shape), tuple(history), start,
                         None, converged, self.method)

    def _start_shape(self, shape) -> np.ndarray:
        arr = np.asarray(shape, float)
        if arr.ndim == 2 and arr.shape[0] != self.model.n_points:  # e.g. a 68-point start for a face78 model
            arr = load_scheme(self.model.scheme).coerce(arr)[0]
        return check_shape(arr, self.model.n_points, what="initial shape").copy()

    def _search(self, grey, start, pins, last_only):
        raise NotImplementedError

    def _pins(self, pinned) -> Pins | None:
        if not pinned:
            return None
        idx = np.array([int(i) for i in pinned], dtype=int)
        if ((idx < 0) | (idx >= self.model.n_points)).any():
            raise FitError(f"pinned point indices must lie in 0…{self.model.n_points - 1}, got {sorted(pinned)}")
        xy = check_shape([pinned[i] for i in pinned], what="pinned points")
        return idx, xy

    def _constrain(self, pts: np.ndarray, pins: Pins | None, to_frame: SimilarityTransform):
        """PDM-constrain frame points; pinned points (image pixels) are held and then reset exactly."""
        fit = self.model.pdm.fit(pts, pins=None if pins is None else (pins[0], to_frame(pins[1])),
                                 pin_weight=PIN_WEIGHT, n_iter=3, prior=PIN_PRIOR)
        return fit.shape, fit.b

    @staticmethod
    def _step(level: int, iteration: int, shape_img: np.ndarray, b, before: np.ndarray, after: np.ndarray,
              pins: Pins | None) -> FitStep:
        if pins is not None:
            shape_img[pins[0]] = pins[1]
        moved = int((np.linalg.norm(after - before, axis=1) > 0.5).sum())
        return FitStep(level, iteration, shape_img, np.asarray(b, float), moved)


class SdmFitter(_Algorithm):
    """Supervised descent: the model's trained regression cascade, the PDM constraining every stage."""

    method = "sdm"

    def __init__(self, model: ActiveShapeModel):
        if model.refiner is None:
            raise FitError("this model has no trained refinement cascade (trained --classic-only); use classic")
        super().__init__(model)

    def residual_move(self, image_or_grey: np.ndarray, shape: np.ndarray, view=None) -> float:
        """Mean move (frame pixels) the last stage would still apply to ``shape``: small for a converged fit
        (``view``: :func:`local_view`'s result for ``shape`` when the caller has it).

        Parameters
        ----------
        image_or_grey : ndarray
            The photo, or its grey levels (2-D).
        shape : ndarray, shape (n_points, 2)
            A fitted shape, pixels.
        view : (ndarray, SimilarityTransform), optional
            :func:`local_view`'s result for ``shape``; None computes it.

        Returns
        -------
        float
            The mean move in frame pixels.
        """
        m = self.model
        if view is None:
            grey = image_or_grey if image_or_grey.ndim == 2 else to_grey_float(image_or_grey)
            view = local_view(m.frame, grey, shape)
        grey, to_small = view
        shape = to_small(shape)
        t = m.frame.to_frame(shape)
        pts = t(shape)
        moved = m.refiner.step(m.refiner.n_stages - 1, m.frame, grey, t, pts)
        return float(np.linalg.norm(moved - pts, axis=1).mean())

    def _search(self, grey, start, pins, last_only):
        frame, reg = self.model.frame, self.model.refiner
        first = reg.n_stages - 1 if last_only else 0
        t0 = frame.to_frame(start)
        _, b0 = constrain_shapes(self.model.pdm, t0(start))
        history = [FitStep(first, 0, start.copy(), b0, 0)]
        shape = start.copy()
        converged = []
        for k in range(first, reg.n_stages):
            t = frame.to_frame(shape)
            pts = t(shape)
            new, b = self._constrain(reg.step(k, frame, grey, t, pts), pins, t)
            step = self._step(k, 1, t.inverse()(new), b, pts, new, pins)
            shape = step.shape.copy()
            history.append(step)
            converged.append(step.n_moved == 0)
        return shape, history, tuple(converged)


class ClassicFitter(_Algorithm):
    """Cootes 1995: per level (coarse to fine) profile search along the contour normals (2-D for points off
    contours, e.g. the pupils), then the PDM fit, until most points stop moving."""

    method = "classic"

    def _search(self, grey, start, pins, last_only):
        model = self.model
        frame, prof, sch = model.frame, model.profiles, load_scheme(model.scheme)
        ns, m = N_SEARCH, prof.half_length
        free = ~on_contour(sch)
        t0 = frame.to_frame(start)
        _, b0 = constrain_shapes(model.pdm, t0(start))
        history = [FitStep(0 if last_only else model.n_levels - 1, 0, start.copy(), b0, 0)]
        shape = start.copy()
        converged = []
        grid = np.stack(np.meshgrid(np.arange(-ns, ns + 1), np.arange(-ns, ns + 1)), -1).reshape(-1, 2).astype(float)
        for level in range(0 if last_only else model.n_levels - 1, -1, -1):
            t = frame.to_frame(shape)
            img = frame.warp(grey, t)
            for _ in range(level):
                img = cv2.pyrDown(img)
            f = 2.0 ** level
            pts = t(shape)
            done = False
            for it in range(1, MAX_ITER + 1):
                lp = pts / f
                normals = sch.normals(lp)
                tang = tangents(normals)
                offsets = np.zeros(len(lp))
                target = lp.copy()
                on = ~free
                if on.any():
                    wins = profile_windows(img, lp[on], normals[on], m, ns)
                    best = np.argmin(prof.cost(level, wins, 0, on), axis=1) - ns
                    target[on] += best[:, None] * normals[on]
                    offsets[on] = best
                if free.any():
                    cen = (lp[free][:, None, :] + grid[None, :, 0, None] * normals[free][:, None, :]
                           + grid[None, :, 1, None] * tang[free][:, None, :]).reshape(-1, 2)
                    nf = int(free.sum())
                    rep = lambda a: np.repeat(a, len(grid), axis=0)  # noqa: E731
                    cost = (prof.cost(level, profiles_at(img, cen, rep(normals[free]), m).reshape(nf, len(grid), -1),
                                      0, free)
                            + prof.cost(level, profiles_at(img, cen, rep(tang[free]), m).reshape(nf, len(grid), -1),
                                        1, free))
                    g = grid[np.argmin(cost, axis=1)]
                    target[free] += g[:, :1] * normals[free] + g[:, 1:] * tang[free]
                    offsets[free] = np.abs(g).max(axis=1)
                new, b = self._constrain(target * f, pins, t)
                step = self._step(level, it, t.inverse()(new), b, pts, new, pins)
                history.append(step)
                pts = new
                shape = step.shape.copy()
                if (np.abs(offsets) <= ns / 2).mean() >= CONVERGED_FRACTION or step.n_moved == 0:
                    done = True
                    break
            converged.append(done)
        return shape, history, tuple(converged)


def algorithm(model: ActiveShapeModel, method: str | None = None) -> _Algorithm:
    """The fitter for ``method`` (``None``: sdm where the model has its cascade, else classic).

    Parameters
    ----------
    model : ActiveShapeModel
        The model.
    method : str, optional
        ``"sdm"`` or ``"classic"``.

    Returns
    -------
    SdmFitter or ClassicFitter
        The algorithm.

    Raises
    ------
    FitError
        A method the model does not offer.
    """
    method = method or (DEFAULT_METHOD if model.refiner is not None else "classic")
    if method not in model.methods:
        raise FitError(f"unknown or untrained fitting method {method!r}; this model offers {', '.join(model.methods)}")
    return SdmFitter(model) if method == "sdm" else ClassicFitter(model)
