"""Active Shape Model: PDM + grey-level profiles (Cootes 1995, method ``"classic"``) and a trained cascaded
regression refinement on HOG-like descriptors (method ``"sdm"``, the default), both constrained by the PDM.

All searching happens in a normalised face frame (:mod:`engine.frame`) fixed by the current shape, so the cost does
not depend on the photo's size. ``fit`` keeps every level and iteration in :class:`FitResult.history`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Mapping, Sequence

import cv2
import numpy as np

import resources
from engine.constants import DEFAULT_SCHEME, PDM_CLAMP_SIGMAS
from engine.dataset import LabelledImage
from engine.detect import FaceDetection, detect_face
from engine.errors import FitError, ModelError, ShapeError
from engine.frame import FaceFrame
from engine.imageio import read_image, to_grey_float
from engine.model_io import load_model, meta_info, require, save_model
from engine.pdm import PointDistributionModel
from engine.procrustes import SimilarityTransform
from engine.profiles import ProfileModel, profile_windows, profiles_at, tangents
from engine.progress import ProgressCallback
from engine.refine import CascadeRegressor
from engine.scheme import LandmarkScheme, load_scheme
from engine.shapes_io import load_shape
from engine.validation import check_in_image, check_nondegenerate, check_shape

KIND = "asm"
METHODS = ("sdm", "classic")
DEFAULT_METHOD = "sdm"
#: Weight of a pinned point relative to the others in the PDM fit.
PIN_WEIGHT = 10.0
#: A level has converged when this fraction of points found their best match within the central half of the search.
CONVERGED_FRACTION = 0.9
#: Prior weight on ``b`` (× 1/λ) in the weighted PDM fit with pinned points, in model-frame units. Weight and prior
#: were chosen on a helen-train hold-out: pinning the 3 worst points of a fit to the truth brings the other points'
#: NME from 4.48 % to 3.91 % (weight 200 and a negligible prior made it 6.7 %: the pins dictated the whole shape).
PIN_PRIOR = 1e-4

TRAIN_DEFAULTS = dict(
    n_levels=3, half_length=4, eye_distance=60.0, variance_kept=0.99, mirror=True, n_detect=150, n_starts=3,
    cells=(17, 12, 8, 6, 5), grid=2, n_bins=8, ridge=1.5, refine=True, seed=0,
)
FIT_DEFAULTS = dict(n_search=3, max_iter=6, search_2d=False, constrain_last=True, refine_only=None)


@dataclass(frozen=True)
class FitStep:
    """One step of a fit: pyramid level (classic) or regression stage (sdm), iteration (0 = the start)."""

    level: int
    iteration: int
    shape: np.ndarray  # (n_points, 2) image pixels
    b: np.ndarray  # PDM parameters
    n_moved: int  # points that moved more than half a frame pixel


@dataclass(frozen=True)
class FitResult:
    """Outcome of :meth:`ActiveShapeModel.fit`."""

    shape: np.ndarray  # (n_points, 2) image pixels
    quality: np.ndarray  # (n_points,) profile Mahalanobis distance per profile element (lower = better)
    history: tuple[FitStep, ...]  # history[0] is the start
    init_shape: np.ndarray
    detection: FaceDetection | None
    converged: tuple[bool, ...]  # per level (classic) or stage (sdm)
    method: str = DEFAULT_METHOD


# ----------------------------------------------------------------------------------------------------------------
# Pose helpers

def _pose_params(t: SimilarityTransform, anchor: np.ndarray) -> tuple[float, float, np.ndarray]:
    """(scale, rotation, image position of ``anchor``) of a reference → image transform."""
    return t.scale, t.rotation, t(anchor[None])[0]


def _pose_from(scale: float, rotation: float, anchor_image: np.ndarray, anchor: np.ndarray) -> SimilarityTransform:
    c, s = np.cos(rotation), np.sin(rotation)
    t = anchor_image - scale * np.array([[c, -s], [s, c]]) @ anchor
    return SimilarityTransform(float(scale), float(rotation), (float(t[0]), float(t[1])))


def _rotate(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _box_params(t: SimilarityTransform, box, anchor, angle: float = 0.0) -> np.ndarray:
    x, y, w, h = box
    s, r, q = _pose_params(t, anchor)
    off = _rotate(q - np.array([x + w / 2, y + h / 2]), -angle) / w  # in the turned box's frame (inverse of _from_box)
    return np.array([s / w, r - angle, off[0], off[1]])


def _eye_params(t: SimilarityTransform, eyes, anchor) -> np.ndarray:
    a, b = np.asarray(eyes[0], float), np.asarray(eyes[1], float)
    v = b - a
    de, phi = float(np.hypot(*v)), float(np.arctan2(v[1], v[0]))
    s, r, q = _pose_params(t, anchor)
    off = _rotate(q - (a + b) / 2, -phi) / de
    return np.array([s / de, r - phi, off[0], off[1]])


def _from_box(p: np.ndarray, box, anchor, angle: float = 0.0) -> SimilarityTransform:
    x, y, w, h = box
    q = np.array([x + w / 2, y + h / 2]) + _rotate(p[2:] * w, angle)  # a box turned by angle turns the pose with it
    return _pose_from(p[0] * w, p[1] + angle, q, anchor)


def _from_eyes(p: np.ndarray, eyes, anchor) -> SimilarityTransform:
    a, b = np.asarray(eyes[0], float), np.asarray(eyes[1], float)
    v = b - a
    de, phi = float(np.hypot(*v)), float(np.arctan2(v[1], v[0]))
    q = (a + b) / 2 + _rotate(p[2:] * de, phi)
    return _pose_from(p[0] * de, p[1] + phi, q, anchor)


def constrain_shapes(pdm: PointDistributionModel, shapes: np.ndarray, weights: np.ndarray | None = None, *,
                     n_iter: int = 3, sigmas: float = PDM_CLAMP_SIGMAS, prior: float = PIN_PRIOR) -> tuple[np.ndarray, np.ndarray]:
    """Batch PDM constraint of ``(N, n, 2)`` shapes (:meth:`PointDistributionModel.fit` with the ASM's iterations
    and prior); returns (shapes, b (N, k))."""
    fit = pdm.fit(shapes, weights, n_iter=n_iter, sigmas=sigmas, prior=prior)
    return fit.shape, fit.b


# ----------------------------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ActiveShapeModel:
    """A trained ASM: shape model, face frame, profile models, optional refinement cascade, detector → pose map."""

    scheme: str
    pdm: PointDistributionModel
    frame: FaceFrame
    profiles: ProfileModel
    refiner: CascadeRegressor | None
    box_map: np.ndarray  # (4,) reference pose from a face box
    eye_map: np.ndarray  # (4,) reference pose from the two eye centres
    use_eyes: bool  # whether an eye-based start is tried besides the box
    fallback_box: np.ndarray  # (3,) centre x, y (fractions of the image) and side (fraction of the shorter side)
    info: dict

    @property
    def n_points(self) -> int:
        """Number of landmarks."""
        return self.pdm.n_points

    @property
    def n_levels(self) -> int:
        """Number of pyramid levels of the classic search."""
        return self.profiles.n_levels

    @property
    def methods(self) -> tuple[str, ...]:
        """Fitting methods this model supports."""
        return METHODS if self.refiner is not None else ("classic",)

    # ---------------------------------------------------------------------------------------------------- training
    @classmethod
    def from_images(cls, items: Sequence[LabelledImage] | Sequence[tuple[np.ndarray, np.ndarray]], *,
                    scheme: str = DEFAULT_SCHEME, progress: ProgressCallback | None = None,
                    **options) -> "ActiveShapeModel":
        """Train on labelled images (``LabelledImage`` or ``(image, shape)`` pairs); options: see TRAIN_DEFAULTS."""
        unknown = set(options) - set(TRAIN_DEFAULTS)
        if unknown:
            raise TypeError(f"unknown training options: {', '.join(sorted(unknown))}")
        opt = {**TRAIN_DEFAULTS, **options}
        start_time = time.perf_counter()
        sch = load_scheme(scheme)
        rng = np.random.default_rng(opt["seed"])
        colour, greys, shapes = _load_items(items, sch, progress)
        if len(greys) < 2:
            raise ShapeError("an ASM needs at least two labelled images")
        n_orig = len(greys)
        if opt["mirror"] and sch.mirror is not None:
            for i in range(n_orig):
                greys.append(np.ascontiguousarray(greys[i][:, ::-1]))
                shapes.append(sch.mirror_shape(shapes[i], greys[i].shape[1]))
        truths = np.stack(shapes)
        pdm = PointDistributionModel.from_shapes(truths, variance_kept=opt["variance_kept"], scheme=sch.name)
        frame = FaceFrame.from_mean(pdm.mean, sch.normalisation, eye_distance=opt["eye_distance"])
        profiles = _train_profiles(sch, frame, greys, truths, opt["n_levels"], opt["half_length"])
        anchor = frame.centre
        # Detector box / eyes → reference pose, learnt on a subset of the (unmirrored) training photos.
        order = rng.permutation(n_orig)[: opt["n_detect"]]
        records = []  # (training index, detection) of the faces the detector found
        for j, i in enumerate(order):
            if progress is not None and j % 25 == 0:
                progress(j, len(order), "detector → pose")
            det = detect_face(colour[i])
            if det is not None and _box_holds(det.box, truths[i]):
                records.append((int(i), det))
        poses = {i: SimilarityTransform.estimate(frame.reference, truths[i]) for i, _ in records}
        if len(records) >= 5:
            box_map = np.median([_box_params(poses[i], d.box, anchor, d.angle) for i, d in records], axis=0)
            fallback = np.median([_relative_box(d.box, greys[i].shape) for i, d in records], axis=0)
        else:  # too few detections: map the truth's bounding box instead
            bp = [_box_params(SimilarityTransform.estimate(frame.reference, s), _bbox(s), anchor) for s in truths[:n_orig]]
            box_map = np.median(bp, axis=0)
            fallback = np.median([_relative_box(_bbox(s), g.shape) for s, g in zip(truths, greys)], axis=0)
        with_eyes = [(i, d) for i, d in records if d.eyes is not None]
        eye_map = (np.median([_eye_params(poses[i], d.eyes, anchor) for i, d in with_eyes], axis=0)
                   if len(with_eyes) >= 5 else np.zeros(4))
        residuals, use_eyes = _init_residuals(poses, records, box_map, eye_map, anchor)
        refiner = None
        if opt["refine"]:
            greys, truths = _prescale(frame, sch, greys, truths)
            starts = _sample_starts(frame, truths, residuals, opt["n_starts"], rng)
            refiner = CascadeRegressor.train(
                frame, greys, truths, starts, cells=opt["cells"], grid=opt["grid"], n_bins=opt["n_bins"],
                ridge=opt["ridge"], constrain=lambda s: constrain_shapes(pdm, s)[0], progress=progress)
        info = {"n_images": n_orig, "mirror": bool(opt["mirror"]), "n_detected": len(records),
                "n_eyes": len(with_eyes), "seconds": round(time.perf_counter() - start_time, 2),
                "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in opt.items()}}
        return cls(sch.name, pdm, frame, profiles, refiner, box_map, eye_map, use_eyes, fallback, info)

    # ---------------------------------------------------------------------------------------------------- fitting
    def initial_shapes(self, init) -> list[np.ndarray]:
        """Start shapes (image pixels) from a FaceDetection (box, plus eyes when found), a box or a shape."""
        anchor = self.frame.centre
        if isinstance(init, FaceDetection):
            starts = [_from_box(self.box_map, init.box, anchor, init.angle)(self.frame.reference)]
            if self.use_eyes and init.eyes is not None:
                starts.append(_from_eyes(self.eye_map, init.eyes, anchor)(self.frame.reference))
            return starts
        arr = np.asarray(init, float)
        if arr.shape == (4,):
            if not np.isfinite(arr).all() or arr[2] <= 0 or arr[3] <= 0:
                raise FitError(f"initial box must be x, y, w, h with positive size, got {arr.tolist()}")
            return [_from_box(self.box_map, tuple(arr), anchor)(self.frame.reference)]
        if arr.ndim == 2 and arr.shape[0] != self.n_points:  # e.g. a 68-point start for a face78 model
            arr = load_scheme(self.scheme).coerce(arr)[0]
        return [check_shape(arr, self.n_points, what="initial shape").copy()]

    def centre_box(self, image_shape: tuple[int, ...]) -> tuple[float, float, float, float]:
        """The face box typical of the training photos, placed in an image of this size (detector-miss fallback)."""
        h, w = image_shape[:2]
        side = self.fallback_box[2] * min(h, w)
        return (self.fallback_box[0] * w - side / 2, self.fallback_box[1] * h - side / 2, side, side)

    def fit(self, image: np.ndarray, init=None, pinned: Mapping[int, tuple[float, float]] | None = None,
            **options) -> FitResult:
        """Fit the landmarks to ``image``; ``init`` None (detect), a box, a FaceDetection or a shape.

        Options: ``method`` ("sdm" default, "classic"); ``refine_only`` (default: True when ``init`` is a shape) runs
        only the finest level (classic) or the last stage (sdm), so re-fitting a fitted shape (the GUI after a drag)
        does not move it away; classic: ``n_search``, ``max_iter``, ``search_2d`` (2-D search for every point);
        sdm: ``constrain_last`` (PDM after the last stage, default True).
        Pinned points stay exactly where given; the rest follows the model. With a detection that found both eyes,
        the fit runs from the box and from the eyes and keeps the better (profile distance, and for sdm how far the
        last stage would still move it).
        """
        method = options.pop("method", None) or (DEFAULT_METHOD if self.refiner is not None else "classic")
        if method not in self.methods:
            raise FitError(f"unknown or untrained fitting method {method!r}; this model offers {', '.join(self.methods)}")
        unknown = set(options) - set(FIT_DEFAULTS)
        if unknown:
            raise TypeError(f"unknown fit options: {', '.join(sorted(unknown))}")
        opt = {**FIT_DEFAULTS, **options}
        image = np.asarray(image)
        if image.ndim not in (2, 3) or image.size == 0:
            raise FitError(f"expected a grey or colour image, got an array of shape {image.shape}")
        grey = image if image.dtype == np.float32 and image.ndim == 2 else to_grey_float(image)
        if init is None:
            init = detect_face(image)
            if init is None:
                raise FitError("no face found in the image (give an initial box or shape)")
        detection = init if isinstance(init, FaceDetection) else None
        if opt["refine_only"] is None:  # a start shape is (nearly) fitted already: only the finest level / last stage
            opt["refine_only"] = np.ndim(init) == 2
        pins = self._pins(pinned)
        results = []
        for start in self.initial_shapes(init):  # box and (when found) eye starts
            check_in_image(start, image.shape, "the start shape (from the box or shape given)")
            if pins is not None:
                start[pins[0]] = pins[1]
            if method == "classic":
                shape, history, converged = self._classic(grey, start, pins, opt)
            else:
                shape, history, converged = self._refine(grey, start, pins, opt)
            results.append(FitResult(shape, self.quality(grey, shape), tuple(history), start, detection, converged,
                                     method))
        if len(results) == 1:
            return results[0]
        # Keep the fit whose profiles match best and (sdm) that the last stage would move least, each relative to
        # the candidates' mean: on the helen-train hold-out this picks better than profiles alone (NME 4.95 → 4.86 %).
        q = np.array([r.quality.mean() for r in results])
        score = q / q.mean()
        if method == "sdm":
            c = np.array([self._residual_move(grey, r.shape) for r in results])
            score = score + c / max(c.mean(), 1e-9)
        return results[int(np.argmin(score))]

    def _residual_move(self, grey: np.ndarray, shape: np.ndarray) -> float:
        """Mean move (frame pixels) the last regression stage would still apply to ``shape``."""
        t = self.frame.to_frame(shape)
        pts = t(shape)
        moved = self.refiner.step(self.refiner.n_stages - 1, self.frame, grey, t, pts)
        return float(np.linalg.norm(moved - pts, axis=1).mean())

    def _pins(self, pinned) -> tuple[np.ndarray, np.ndarray] | None:
        if not pinned:
            return None
        idx = np.array([int(i) for i in pinned], dtype=int)
        if ((idx < 0) | (idx >= self.n_points)).any():
            raise FitError(f"pinned point indices must lie in 0…{self.n_points - 1}, got {sorted(pinned)}")
        xy = check_shape([pinned[i] for i in pinned], what="pinned points")
        return idx, xy

    def _constrain(self, pts: np.ndarray, pins, to_frame: SimilarityTransform) -> tuple[np.ndarray, np.ndarray]:
        """PDM-constrain frame points; pinned points (image pixels) are held and then reset exactly."""
        fit = self.pdm.fit(pts, pins=None if pins is None else (pins[0], to_frame(pins[1])), pin_weight=PIN_WEIGHT,
                           n_iter=3, prior=PIN_PRIOR)
        return fit.shape, fit.b

    def _step(self, level: int, iteration: int, shape_img: np.ndarray, b, before: np.ndarray,
              after: np.ndarray, pins) -> FitStep:
        if pins is not None:
            shape_img[pins[0]] = pins[1]
        moved = int((np.linalg.norm(after - before, axis=1) > 0.5).sum())
        return FitStep(level, iteration, shape_img, np.asarray(b, float), moved)

    def _refine(self, grey, start, pins, opt):
        frame, reg = self.frame, self.refiner
        t0 = frame.to_frame(start)
        _, b0 = constrain_shapes(self.pdm, t0(start))
        history = [FitStep(reg.n_stages - 1 if opt["refine_only"] else 0, 0, start.copy(), b0, 0)]
        shape = start.copy()
        converged = []
        for k in range(reg.n_stages - 1 if opt["refine_only"] else 0, reg.n_stages):
            t = frame.to_frame(shape)
            pts = t(shape)
            moved = reg.step(k, frame, grey, t, pts)
            new, b = self._constrain(moved, pins, t)
            if k == reg.n_stages - 1 and not opt["constrain_last"]:
                new = moved if pins is None else _pinned(moved, pins, t)
            shape = t.inverse()(new)
            step = self._step(k, 1, shape.copy(), b, pts, new, pins)
            shape = step.shape.copy()
            history.append(step)
            converged.append(step.n_moved == 0)
        return shape, history, tuple(converged)

    def _classic(self, grey, start, pins, opt):
        frame, prof, sch = self.frame, self.profiles, load_scheme(self.scheme)
        ns, m = int(opt["n_search"]), prof.half_length
        free = np.ones(self.n_points, bool) if opt["search_2d"] else ~_on_contour(sch)
        t0 = frame.to_frame(start)
        _, b0 = constrain_shapes(self.pdm, t0(start))
        history = [FitStep(0 if opt["refine_only"] else self.n_levels - 1, 0, start.copy(), b0, 0)]
        shape = start.copy()
        converged = []
        grid = np.stack(np.meshgrid(np.arange(-ns, ns + 1), np.arange(-ns, ns + 1)), -1).reshape(-1, 2).astype(float)
        for level in range(0 if opt["refine_only"] else self.n_levels - 1, -1, -1):
            t = frame.to_frame(shape)
            img = frame.warp(grey, t)
            for _ in range(level):
                img = cv2.pyrDown(img)
            f = 2.0 ** level
            pts = t(shape)
            done = False
            for it in range(1, int(opt["max_iter"]) + 1):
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
                    cost = (prof.cost(level, profiles_at(img, cen, rep(normals[free]), m).reshape(nf, len(grid), -1), 0, free)
                            + prof.cost(level, profiles_at(img, cen, rep(tang[free]), m).reshape(nf, len(grid), -1), 1, free))
                    g = grid[np.argmin(cost, axis=1)]
                    target[free] += g[:, :1] * normals[free] + g[:, 1:] * tang[free]
                    offsets[free] = np.abs(g).max(axis=1)
                new, b = self._constrain(target * f, pins, t)
                shape_img = t.inverse()(new)
                step = self._step(level, it, shape_img, b, pts, new, pins)
                history.append(step)
                pts = new
                shape = step.shape.copy()
                if (np.abs(offsets) <= ns / 2).mean() >= CONVERGED_FRACTION or step.n_moved == 0:
                    done = True
                    break
            converged.append(done)
        return shape, history, tuple(converged)

    def quality(self, image_or_grey: np.ndarray, shape: np.ndarray) -> np.ndarray:
        """Per-point profile distance at the finest level (squared Mahalanobis / profile length)."""
        grey = image_or_grey if image_or_grey.ndim == 2 else to_grey_float(image_or_grey)
        sch = load_scheme(self.scheme)
        t = self.frame.to_frame(shape)
        img = self.frame.warp(grey, t)
        pts = t(shape)
        normals = sch.normals(pts)
        m = self.profiles.half_length
        q = self.profiles.cost(0, profiles_at(img, pts, normals, m)[:, None, :], 0)[:, 0]
        free = ~_on_contour(sch)
        q[free] = 0.5 * (q[free] + self.profiles.cost(0, profiles_at(img, pts, tangents(normals), m)[:, None, :],
                                                       1)[free, 0])
        return q / (2 * m + 1)

    # ---------------------------------------------------------------------------------------------------- files
    def save(self, path: str | Path) -> None:
        """Save as a versioned ``.npz`` model (no pickle)."""
        arrays = {**self.pdm.to_arrays("pdm_"), **self.profiles.to_arrays("prof_"),
                  "reference": self.frame.reference, "frame_size": np.array(self.frame.size, np.int32),
                  "box_map": self.box_map, "eye_map": self.eye_map, "fallback_box": self.fallback_box}
        if self.refiner is not None:
            arrays.update(self.refiner.to_arrays("sdm_"))
        meta = {"scheme": self.scheme, "n_points": self.n_points, "use_eyes": bool(self.use_eyes),
                "refined": self.refiner is not None, "info": self.info}
        save_model(path, KIND, meta, arrays)

    @classmethod
    def load(cls, path: str | Path, scheme: str | None = None) -> "ActiveShapeModel":
        """Load a model saved by :meth:`save`."""
        meta, arrays = load_model(path, KIND, scheme=scheme)
        pdm = PointDistributionModel.from_arrays(arrays, meta, path, "pdm_")
        n = pdm.n_points
        reference = require(arrays, path, "reference", (n, 2))
        size = require(arrays, path, "frame_size", (2,))
        profiles = ProfileModel.from_arrays(arrays, path, "prof_")
        if profiles.mean.shape[1] != n:
            raise ModelError(f"{path}: profile models are for {profiles.mean.shape[1]} points, the PDM for {n}")
        refiner = CascadeRegressor.from_arrays(arrays, n, path, "sdm_") if meta.get("refined") else None
        try:
            sch = load_scheme(str(meta.get("scheme")))
        except Exception as exc:  # noqa: BLE001 - any scheme problem makes the model unusable
            raise ModelError(f"{path}: unknown scheme {meta.get('scheme')!r} ({exc})") from None
        if sch.n_points != n:
            raise ModelError(f"{path}: scheme {sch.name!r} has {sch.n_points} points, the model {n}")
        return cls(sch.name, pdm, FaceFrame(reference, (int(size[0]), int(size[1]))), profiles, refiner,
                   require(arrays, path, "box_map", (4,)), require(arrays, path, "eye_map", (4,)),
                   bool(meta.get("use_eyes")), require(arrays, path, "fallback_box", (3,)), meta_info(meta, path))


# ----------------------------------------------------------------------------------------------------------------
# Training helpers

def _load_items(items, sch: LandmarkScheme, progress) -> tuple[list, list, list]:
    colour, greys, shapes = [], [], []
    for j, item in enumerate(items):
        if progress is not None and j % 50 == 0:
            progress(j, len(items), "loading images")
        if isinstance(item, LabelledImage):
            image = read_image(item.image)
            shape, _ = load_shape(item.landmarks, sch)
            what = str(item.landmarks)
        else:
            image, pts = item
            shape, _ = sch.coerce(np.asarray(pts, float))
            what = f"training shape {j}"
            shape = check_nondegenerate(check_shape(shape, sch.n_points, what=what), what)
        image = np.asarray(image)
        check_in_image(shape, image.shape, what)
        colour.append(image)
        greys.append(to_grey_float(image))
        shapes.append(shape)
    return colour, greys, shapes


def _train_profiles(sch, frame, greys, truths, n_levels, m) -> ProfileModel:
    out = np.empty((len(greys), n_levels, truths.shape[1], 2, 2 * m + 1))
    for i, (g, s) in enumerate(zip(greys, truths)):
        t = frame.to_frame(s)
        img = frame.warp(g, t)
        pts = t(s)
        for level in range(n_levels):
            if level:
                img = cv2.pyrDown(img)
            lp = pts / 2.0 ** level
            normals = sch.normals(lp)
            out[i, level, :, 0] = profiles_at(img, lp, normals, m)
            out[i, level, :, 1] = profiles_at(img, lp, tangents(normals), m)
    return ProfileModel.from_profiles(out, m)


def _prescale(frame: FaceFrame, sch: LandmarkScheme, greys: list, truths: np.ndarray) -> tuple[list, np.ndarray]:
    """Training photos area-resized so the face is about frame-sized (the per-sample frame warps then stay cheap)."""
    a, b = sch.normalisation
    ref = float(np.linalg.norm(frame.reference[a] - frame.reference[b]))
    out_g, out_s = [], truths.copy()
    for i, g in enumerate(greys):
        f = ref / float(np.linalg.norm(truths[i, a] - truths[i, b]))
        if f < 0.8:
            h, w = g.shape
            nw, nh = max(2, round(w * f)), max(2, round(h * f))
            g = cv2.resize(g, (nw, nh), interpolation=cv2.INTER_AREA)
            out_s[i] = (truths[i] + 0.5) * [nw / w, nh / h] - 0.5
        out_g.append(g)
    return out_g, out_s


def _bbox(shape: np.ndarray) -> tuple[float, float, float, float]:
    lo, hi = shape.min(axis=0), shape.max(axis=0)
    return float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])


def _box_holds(box, shape: np.ndarray) -> bool:
    x, y, w, h = box
    c = shape.mean(axis=0)
    return x <= c[0] <= x + w and y <= c[1] <= y + h


def _relative_box(box, image_shape) -> np.ndarray:
    x, y, w, h = box
    ih, iw = image_shape[:2]
    return np.array([(x + w / 2) / iw, (y + h / 2) / ih, w / min(ih, iw)])


def _residual(t_true: SimilarityTransform, t_init: SimilarityTransform) -> SimilarityTransform:
    """``E`` with ``t_init = t_true ∘ E`` (reference → reference)."""
    return t_true.inverse().compose(t_init)


def _init_residuals(poses, records, box_map, eye_map, anchor) -> tuple[list, bool]:
    """Residual transforms of the learnt box (and eye) starts on the detected training faces; whether eyes are used."""
    by_box, by_eyes = [], []
    for i, det in records:
        e_box = _residual(poses[i], _from_box(box_map, det.box, anchor, det.angle))
        by_box.append(e_box)
        if det.eyes is not None and eye_map[0] > 0:
            by_eyes.append(_residual(poses[i], _from_eyes(eye_map, det.eyes, anchor)))
    if len(by_eyes) < 5:
        return by_box, False
    return by_box + by_eyes, True  # both starts are tried when fitting, so the cascade learns from both


def _sample_starts(frame: FaceFrame, truths: np.ndarray, residuals, n_starts: int, rng) -> list[tuple[int, np.ndarray]]:
    """Initial shapes for training the cascade: each truth's pose spoilt by a random empirical init error + jitter."""
    c = frame.centre
    starts = []
    for i, s in enumerate(truths):
        t_true = SimilarityTransform.estimate(frame.reference, s)
        for _ in range(n_starts):
            if residuals:
                e = residuals[int(rng.integers(len(residuals)))]
            else:
                e = _pose_from(float(np.exp(rng.normal(0, 0.08))), float(rng.normal(0, 0.08)), c + rng.normal(0, 4.0, 2), c)
            jitter = _pose_from(float(np.exp(rng.normal(0, 0.03))), float(rng.normal(0, 0.03)),
                                c + rng.normal(0, 1.5, 2), c)
            starts.append((i, t_true.compose(e.compose(jitter))(frame.reference)))
    return starts


def _pinned(points: np.ndarray, pins, to_frame: SimilarityTransform) -> np.ndarray:
    """Frame points with the pinned ones (image pixels) put exactly in place."""
    out = points.copy()
    out[pins[0]] = to_frame(pins[1])
    return out


def _on_contour(sch: LandmarkScheme) -> np.ndarray:
    on = np.zeros(sch.n_points, bool)
    for entry_i, entry in enumerate(sch.contour_of()):
        on[entry_i] = entry is not None
    return on


# ----------------------------------------------------------------------------------------------------------------

def default_model_path() -> Path:
    """The bundled default model: ``resources/models/asm-face78.npz``."""
    return resources.path("models", "asm-face78.npz")


@lru_cache(maxsize=1)
def load_default_asm() -> ActiveShapeModel:
    """The bundled default ASM (cached)."""
    path = default_model_path()
    if not path.exists():
        raise ModelError(f"{path}: the default ASM is missing (train it with `mien train-asm DATASET -o {path}`)")
    return ActiveShapeModel.load(path, DEFAULT_SCHEME)
