"""Fitting an :class:`~engine.fitting.asm.ActiveShapeModel` to a photo: :class:`AsmFitter`, what callers use.

It detects the face, runs one of the algorithms of :mod:`engine.fitting.asm_search` (the trained regression cascade
``SdmFitter``, or Cootes 1995's profile search ``ClassicFitter``) from each start the detection gives (YuNet's five
points, the box, Haar's eyes), keeps the one its confidence model trusts most, retries a doubtful fit from the other
starts and the mirrored photo, and seeds a fit with points a user placed. Every fit comes back as a
:class:`~engine.fitting.fit_result.FitResult` with its history, start, confidence and any warning.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Mapping

import numpy as np

from engine.errors import FitError, ShapeError
from engine.fitting.asm import ActiveShapeModel
from engine.fitting.asm_search import SdmFitter, algorithm, local_view, prepare_image, texture
from engine.fitting.confidence import CAP_NME, safe_log
from engine.fitting.detect import FaceDetection, detect_face
from engine.fitting.fit_result import FitResult
from engine.fitting.start_poses import check_box
from engine.shapes.procrustes import SimilarityTransform
from engine.shapes.scheme import load_scheme

#: Below this confidence (probability that the fit succeeded), the mirrored photo and the other detector are tried.
RETRY_BELOW = 0.5
#: Below this mean gradient (grey levels per frame pixel) inside the fitted shape there is no face to fit: the
#: fit's confidence is 0 (HELEN test faces measure 6 to 20, median 10; a flat wall 0).
TEXTURELESS = 1.0
#: When even the most trusted of the retried fits is below this confidence, the confidence no longer tells them
#: apart: the fit that agrees best with the others (the medoid) is kept. On the helen-train hold-out this took the
#: failures from 2 to 1 of 170 and the NME from 4.13 to 4.11 % (hard copy: 4.63 → 4.60 %, 8 → 7 failures); at
#: 0.2 it changed nothing.
CONSENSUS_BELOW = 0.5
#: Whether a doubtful fit also tries the other detector's face.
RETRY_OTHER_DETECTOR = False
#: Below this confidence, the fit comes back with a warning.
WARN_BELOW = 0.5
#: A plain fit within this mean distance of the placed points (eye-corner distances) is kept for them.
SEEDS_GAP = 0.08
#: Points placed must spread over this fraction of the face's width and height to start a fit of their own.
SEEDS_SPAN = 0.3
#: A fit around placed points re-runs only the last stage (classic: the finest level) with them pinned.
SEEDS_LAST_ONLY = True


class AsmFitter:
    """Detection, starts, selection and confidence around one algorithm: what the CLI, the GUI and ``eval-asm``
    call.

    A YuNet detection is fitted from its five points; a Haar one from its box and its eyes, keeping the start the
    model's confidence model (:mod:`engine.fitting.confidence`) trusts most. When that fit's confidence is below
    :data:`RETRY_BELOW`, the other starts (YuNet's box), the mirrored photo and the other detector's face are tried
    too and the most trusted fit wins; one still more likely failed than not comes back with a ``warning``. Models
    without a confidence model keep the fit whose profiles match best and, for sdm, that the last stage would move
    least.
    """

    def __init__(self, model: ActiveShapeModel, *, method: str | None = None, detector: str | None = None):
        self.model = model
        self.algorithm = algorithm(model, method)
        self.detector = detector or model.detector

    @property
    def method(self) -> str:
        """The algorithm's name (``"sdm"`` or ``"classic"``)."""
        return self.algorithm.method

    def to_ibug68(self, shape: np.ndarray) -> np.ndarray:
        """A fitted shape as the 68 iBUG points (for scoring against 68-point labels).

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            A shape in the model's scheme.

        Returns
        -------
        ndarray, shape (68, 2)
            The shape itself for a 68-point model, else its projection to iBUG-68.
        """
        sch = load_scheme(self.model.scheme)
        return shape if sch.n_points == 68 else sch.project_to(shape, "ibug68")

    def detect(self, image: np.ndarray) -> FaceDetection | None:
        """The face this fitter would start from (its detector, then the other as the fallback).

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, C)
            The photo, grey or colour.

        Returns
        -------
        FaceDetection or None
            The detection, or None when no face is found.
        """
        return detect_face(image, self.detector)

    def fit(self, image: np.ndarray) -> FitResult:
        """Detect the face and fit it; :class:`FitError` when no face is found.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, C)
            The photo, grey or colour.

        Returns
        -------
        FitResult
            The fit with its history, confidence and start.

        Raises
        ------
        FitError
            Not an image, or no face found.
        """
        image, grey = prepare_image(image)
        det = self.detect(image)
        if det is None:
            raise FitError("no face found in the image (give a face box or a start shape)")
        return self._from_detection(image, grey, det)

    def fit_from_detection(self, image: np.ndarray, detection: FaceDetection) -> FitResult:
        """Fit from the detection's first starts, keep the most trusted; when it is doubtful, retry from the other
        starts, the mirrored photo and the other detector's face.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, C)
            The photo, grey or colour.
        detection : FaceDetection
            The face to start from.

        Returns
        -------
        FitResult
            The fit with its history, confidence and start.

        Raises
        ------
        FitError
            Not an image.
        """
        return self._from_detection(*prepare_image(image), detection)

    def _from_detection(self, image, grey, detection: FaceDetection) -> FitResult:
        candidates = self._fit_detection(image, grey, detection)
        if self.model.confidence is not None and candidates[0].confidence < RETRY_BELOW:
            candidates += self._retries(image, grey, detection)
            candidates.sort(key=lambda r: -r.confidence)
            if candidates[0].confidence < CONSENSUS_BELOW and len(candidates) >= 3:
                candidates = _by_consensus(self.model, candidates)
        return self._verdict(candidates)

    def fit_from_bb(self, image: np.ndarray, box, *, angle: float = 0.0) -> FitResult:
        """Fit from a face box ``(x, y, w, h)`` (drawn or given by the user), mapped to a start as the default
        detector's boxes are: it should frame the face as that detector does (:meth:`expected_box`).

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, C)
            The photo, grey or colour.
        box : (float, float, float, float)
            ``(x, y, w, h)`` in pixels.
        angle : float, default 0.0
            The box's rotation about its centre, radians.

        Returns
        -------
        FitResult
            The fit with its history, confidence and start.

        Raises
        ------
        FitError
            Not an image, or a malformed box.
        """
        return self.fit_from_detection(image, FaceDetection(check_box(box), angle=float(angle), detector="user"))

    def fit_from_shape(self, image: np.ndarray, shape: np.ndarray, *,
                       pinned: Mapping[int, tuple[float, float]] | None = None) -> FitResult:
        """The whole search from a rough start shape (68 points are derived to the model's scheme).

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, C)
            The photo, grey or colour.
        shape : ndarray, shape (n, 2)
            The start shape, pixels.
        pinned : mapping of int to (float, float), optional
            Point index → image position held exactly.

        Returns
        -------
        FitResult
            The fit with its history, confidence and start.

        Raises
        ------
        FitError
            Not an image.
        ShapeError
            A malformed or degenerate start shape or pins.
        """
        image, grey = prepare_image(image)
        r = self.algorithm._run(image, shape, pinned, last_only=False, grey=grey)
        return self._assessed(grey, r, None)

    def refine(self, image: np.ndarray, shape: np.ndarray, *,
               pinned: Mapping[int, tuple[float, float]] | None = None) -> FitResult:
        """Only the last stage / finest level from a (nearly) fitted shape, ``pinned`` points held exactly.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, C)
            The photo, grey or colour.
        shape : ndarray, shape (n, 2)
            The current shape, pixels.
        pinned : mapping of int to (float, float), optional
            Point index → image position held exactly.

        Returns
        -------
        FitResult
            The fit with its history, confidence and start.

        Raises
        ------
        FitError
            Not an image.
        ShapeError
            A malformed or degenerate shape or pins.
        """
        image, grey = prepare_image(image)
        r = self.algorithm._run(image, shape, pinned, last_only=True, grey=grey)
        return self._assessed(grey, r, None)

    def fit_from_points(self, image: np.ndarray, points: Mapping[int, tuple[float, float]]) -> FitResult:
        """Fit around points a user placed (index → image position), which stay exactly where placed.

        The plain fit from the detected face is kept when it lies within :data:`SEEDS_GAP` of the placed points
        and is not probably wrong. Otherwise a fit started from the reference shape aligned onto the points (when
        they spread over at least :data:`SEEDS_SPAN` of the face's width and height) replaces a probably wrong plain
        fit, or competes with a distant one, the nearer to the points winning. The winner is fitted again with the
        points pinned (the plain fit's last stage, or the whole search from the points' alignment). So a few points
        on one side of the jaw (a poor alignment) cannot spoil a good detection, and a detection of another face
        loses to the placed points.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, C)
            The photo, grey or colour.
        points : mapping of int to (float, float)
            Point index → image position; none: a plain :meth:`fit`.

        Returns
        -------
        FitResult
            The fit with the points exactly where placed; ``start`` ends in ``"seeds"``.

        Raises
        ------
        FitError
            No face found and the points too few or too bunched to start from.
        """
        image, grey = prepare_image(image)
        pins = self.algorithm._pins(points)
        if pins is None:
            return self.fit(image)
        candidates = []
        det = self.detect(image)
        if det is not None:
            candidates.append(self._from_detection(image, grey, det))
        ref = self.model.frame.reference
        span = np.ptp(ref[pins[0]], axis=0) / np.ptp(ref, axis=0)
        if len(pins[0]) >= 2 and (span >= SEEDS_SPAN).all():  # a start from points bunched on one side extrapolates
            t = SimilarityTransform.estimate(ref[pins[0]], pins[1])
            aligned = t(ref)
            try:  # points too close together give a start far off the photo
                r = self.algorithm._run(image, aligned, None, last_only=False, grey=grey)
                candidates.append(_with(r, start="seeds"))
            except ShapeError:
                pass
        if not candidates:
            raise FitError("no face found in the image (place two or more points to start from)")
        sch = load_scheme(self.model.scheme)
        gaps = []
        for r in candidates:
            eye = max(float(np.linalg.norm(r.shape[sch.normalisation[0]] - r.shape[sch.normalisation[1]])), 1e-6)
            gaps.append(float(np.linalg.norm(r.shape[pins[0]] - pins[1], axis=1).mean()) / eye)
        # The fit from the points' own alignment always lies near them (it started there): it replaces the plain
        # fit only when that one misses the placed points by more than SEEDS_GAP.
        plain_ok = det is not None and gaps[0] <= SEEDS_GAP and not candidates[0].probably_wrong
        if plain_ok or len(candidates) == 1:
            best = candidates[0]
        elif det is not None and candidates[0].probably_wrong:  # the detector's fit is doubtful: trust the points'
            best = candidates[-1]
        else:
            best = candidates[int(np.argmin(gaps))]
        if best.start == "seeds":  # the whole search again from the points' alignment, now with them pinned
            r = self.algorithm._run(image, aligned, points, last_only=False, grey=grey)
        else:
            r = self.algorithm._run(image, best.shape, points, last_only=SEEDS_LAST_ONLY, grey=grey)
        return _with(self._assessed(grey, r, best.detection), detection=best.detection,
                     start=f"{best.start} + seeds" if best.start != "seeds" else "seeds")

    def expected_box(self, shape: np.ndarray) -> tuple[float, float, float, float]:
        """The box a user should draw around the face ``shape`` marks (what :meth:`fit_from_bb` expects).

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            A face's landmarks, pixels.

        Returns
        -------
        (float, float, float, float)
            ``(x, y, w, h)`` in pixels.
        """
        return self.model.starts.expected_box(self.model.frame, shape)

    # -------------------------------------------------------------------------------------------- internals
    def candidates(self, image: np.ndarray, detection: FaceDetection) -> list[tuple[FitResult, np.ndarray]]:
        """The fits from the first starts of ``detection`` (as :meth:`fit_from_detection` makes them before any retry)
        with their confidence features: what the confidence model is trained on.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, C)
            The photo, grey or colour.
        detection : FaceDetection
            The face to start from.

        Returns
        -------
        list of (FitResult, ndarray)
            Each first start's fit and its features (:meth:`features`).
        """
        image, grey = prepare_image(image)
        results = self._start_fits(image, grey, detection, "")
        return [(r, self.features(grey, r, detection)) for r in results]

    def _start_fits(self, image, grey, detection: FaceDetection, prefix: str, *, rest: bool = False) -> list[FitResult]:
        """Fits from the detection's first starts (YuNet: its five points alone; Haar: box and eyes), or with
        ``rest`` from the others (YuNet's box)."""
        starts = self.model.starts.starts(self.model.frame, detection)
        # Without a confidence model nothing would trigger the retries: every start is fitted at once.
        single = detection.points is not None and self.model.starts.points_reference is not None
        n_first = 1 if single and self.model.confidence is not None else len(starts)
        chosen = starts[n_first:] if rest else starts[:n_first]
        return [_with(self.algorithm._run(image, start, None, last_only=False, grey=grey), detection=detection,
                      start=prefix + name) for name, start in chosen]

    def _fit_detection(self, image, grey, detection: FaceDetection, prefix: str = "", *,
                       rest: bool = False) -> list[FitResult]:
        """The fits from the first starts of one detection (or the others), most trusted first."""
        results = self._start_fits(image, grey, detection, prefix, rest=rest)
        if not results:
            return []
        if self.model.confidence is None:
            return self._by_profiles(grey, results)
        assessed = [self._assessed(grey, r, detection) for r in results]
        return sorted(assessed, key=lambda r: -r.confidence)

    def _by_profiles(self, grey, results: list[FitResult]) -> list[FitResult]:
        """Without a confidence model: profile distance and (sdm) last-stage move, each relative to the candidates'
        mean (on the helen-train hold-out this picked better than profiles alone, NME 4.95 → 4.86 %)."""
        if len(results) == 1:
            return results
        q = np.array([r.quality.mean() for r in results])
        score = q / q.mean()
        if isinstance(self.algorithm, SdmFitter):
            c = np.array([self.algorithm.residual_move(grey, r.shape) for r in results])
            score = score + c / max(c.mean(), 1e-9)
        return [results[int(i)] for i in np.argsort(score)]

    def _retries(self, image, grey, detection: FaceDetection) -> list[FitResult]:
        """Fits from the detection's other starts, the mirrored photo and the other detector's face (not for a
        user's box)."""
        out = self._fit_detection(image, grey, detection, rest=True)
        sch = load_scheme(self.model.scheme)
        if sch.mirror is not None:
            width = image.shape[1]
            flipped = np.ascontiguousarray(image[:, ::-1])
            _, fgrey = prepare_image(flipped)
            for r in self._fit_detection(flipped, fgrey, mirror_detection(detection, width), "mirrored "):
                shape = sch.mirror_shape(r.shape, width)
                out.append(_with(r, shape=shape, init_shape=sch.mirror_shape(r.init_shape, width),
                                 detection=detection, quality=r.quality[list(sch.mirror)],
                                 history=tuple(replace(s, shape=sch.mirror_shape(s.shape, width)) for s in r.history)))
        if detection.detector == "user" or not RETRY_OTHER_DETECTOR:  # the user chose this face: never another one
            return out
        other = "haar" if detection.detector != "haar" else "yunet"
        det = detect_face(image, other)
        if det is not None and det.detector == other:  # another start on the face, or the face a wrong box missed
            out += self._fit_detection(image, grey, det, f"{other} ")
        return out

    def _verdict(self, candidates: list[FitResult]) -> FitResult:
        best = candidates[0]
        warning = None
        if self.model.confidence is not None and best.confidence < WARN_BELOW:
            warning = (f"the fit is probably wrong (confidence {best.confidence:.2f}, expected error "
                       f"{100 * best.predicted_nme:.0f} % of the eye distance) after {len(candidates)} starts; "
                       "check the face box or place a few points")
        return _with(best, warning=warning, alternatives=tuple(candidates[1:]))

    def features(self, grey, result: FitResult, detection: FaceDetection | None, view=None) -> np.ndarray:
        """The confidence features (:data:`engine.fitting.confidence.FEATURES`) of a finished fit (``view``:
        :func:`local_view` of the photo around it, when the caller has it).

        Parameters
        ----------
        grey : ndarray, shape (H, W)
            The photo's grey levels.
        result : FitResult
            A finished fit.
        detection : FaceDetection or None
            The detection it started from (its five points give the points gap).
        view : (ndarray, SimilarityTransform), optional
            :func:`local_view`'s result for the fit; None computes it.

        Returns
        -------
        ndarray, shape (5,)
            The features in :data:`engine.fitting.confidence.FEATURES` order (log-floored; no points gap: 0 and its
            indicator 0).
        """
        sch = load_scheme(self.model.scheme)
        shape = result.shape
        eye = max(float(np.linalg.norm(shape[sch.normalisation[0]] - shape[sch.normalisation[1]])), 1e-6)
        residual = (self.algorithm.residual_move(grey, shape, view) if isinstance(self.algorithm, SdmFitter)
                    else 0.0)
        marks = _five_marks(sch, shape)
        gap = float("nan")
        if detection is not None and detection.points is not None and marks is not None:
            gap = float(np.linalg.norm(marks - np.asarray(detection.points), axis=1).mean()) / eye
        b = result.history[-1].b
        plaus = float(np.mean(b ** 2 / np.maximum(self.model.pdm.eigenvalues, 1e-12))) if b.size else 0.0
        return np.array([safe_log(result.quality.mean()), safe_log(residual), float(np.isfinite(gap)), safe_log(gap),
                         safe_log(plaus)])

    def _assessed(self, grey, result: FitResult, detection) -> FitResult:
        conf = self.model.confidence
        if conf is None:
            return result
        view = local_view(self.model.frame, grey, result.shape)  # one resize for both measures
        if texture(self.model.frame, grey, result.shape, view) < TEXTURELESS:  # no edges, no face (the
            return _with(result, confidence=0.0, predicted_nme=CAP_NME)  # calibration never saw a blank wall)
        predicted, p_ok = conf.assess(self.features(grey, result, detection, view))
        return _with(result, confidence=p_ok, predicted_nme=predicted)


def _by_consensus(model: ActiveShapeModel, candidates: list[FitResult]) -> list[FitResult]:
    """The candidates with the one nearest the others first (mean point distance, in eye-corner distances)."""
    sch = load_scheme(model.scheme)
    shapes = np.stack([r.shape for r in candidates])
    i, j = sch.normalisation
    eye = np.maximum(np.linalg.norm(shapes[:, i] - shapes[:, j], axis=1), 1e-6)
    gaps = np.linalg.norm(shapes[:, None] - shapes[None], axis=3).mean(axis=2) / eye[:, None]
    best = int(np.argmin(gaps.sum(axis=1)))
    return [candidates[best]] + [r for k, r in enumerate(candidates) if k != best]


def mirror_detection(det: FaceDetection, width: int) -> FaceDetection:
    """The detection of the horizontally flipped photo (x → width − 1 − x; left and right swap).

    Parameters
    ----------
    det : FaceDetection
        A detection in the photo.
    width : int
        The photo's width in pixels.

    Returns
    -------
    FaceDetection
        The same face in the mirrored photo (box, eyes and five points flipped, angle negated).
    """
    x, y, w, h = det.box

    def flip(p):
        return (float(width - 1 - p[0]), float(p[1]))

    eyes = None if det.eyes is None else (flip(det.eyes[1]), flip(det.eyes[0]))
    points = None if det.points is None else tuple(flip(det.points[k]) for k in (1, 0, 2, 4, 3))
    return FaceDetection((float(width - 1 - (x + w)), y, w, h), eyes, -det.angle, points, det.score, det.detector)


def _five_marks(sch, shape: np.ndarray) -> np.ndarray | None:
    """The fit's eye centres, nose tip and mouth corners (YuNet's five points), or None for a foreign scheme."""
    if sch.n_points == 68:
        s = shape
    else:
        try:
            s = sch.project_to(shape, "ibug68")
        except Exception:  # noqa: BLE001 - a scheme without an iBUG-68 derivation has no such marks
            return None
    marks = np.array([s[36:42].mean(axis=0), s[42:48].mean(axis=0), s[30], s[48], s[54]])
    return marks if np.isfinite(marks).all() else None


def _with(result: FitResult, **changes) -> FitResult:
    return replace(result, **changes)


def fit_face(image: np.ndarray, model: ActiveShapeModel | None = None) -> FitResult:
    """Detect the face in ``image`` and fit it with ``model`` (default: the bundled ASM).

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        The photo.
    model : ActiveShapeModel, optional
        The model; None: the bundled default.

    Returns
    -------
    FitResult
        The fit (:meth:`AsmFitter.fit`).

    Raises
    ------
    FitError
        Not an image, or no face found.
    ModelError
        The bundled model is missing or corrupt.
    """
    from engine.fitting.asm import load_default_asm

    return AsmFitter(model if model is not None else load_default_asm()).fit(image)
