"""Training an :class:`~engine.fitting.asm.ActiveShapeModel` on labelled photos: PDM, face frame, profile models, the
detection → start maps and the regression cascade (trained from starts that reproduce the detector's real errors)."""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Sequence

import cv2
import numpy as np

from engine.fitting.asm import ActiveShapeModel, constrain_shapes
from engine.fitting.asm_eval import box_holds_face
from engine.fitting.asm_fitting import AsmFitter, mirror_detection
from engine.constants import DEFAULT_SCHEME
from engine.fitting.confidence import FEATURES, ConfidenceModel
from engine.shapes.dataset import LabelledImage
from engine.fitting.detect import DETECTORS, FaceDetection, detect_face_haar, detect_faces_yunet
from engine.errors import FitError, ShapeError
from engine.fitting.frame import FaceFrame
from engine.files.imageio import read_image, to_grey_float
from engine.shapes.pdm import PointDistributionModel
from engine.shapes.procrustes import SimilarityTransform
from engine.fitting.profiles import ProfileModel, profiles_at, tangents
from engine.progress import ProgressCallback
from engine.fitting.refine import CascadeRegressor
from engine.shapes.scheme import LandmarkScheme, load_scheme
from engine.shapes.shapes_io import load_shape
from engine.fitting.points_regression import PointsRegression, point_inputs
from engine.fitting.start_learning import learn_starts, start_residuals
from engine.fitting.start_poses import pose_from
from engine.shapes.validation import check_in_image, check_nondegenerate, check_shape

TRAIN_DEFAULTS = dict(
    n_levels=3, half_length=4, eye_distance=60.0, variance_kept=0.99, mirror=True, detector="yunet", n_detect=60,
    n_starts=3, cells=(17, 12, 8, 6, 5), grid=2, n_bins=8, ridge=1.5, refine=True, calibrate=0.15,
    augment=(), n_augmented=0, seed=0, points_regression=True,
)
#: Folds of the cross-fitted five-point regression that gives each training face the start a fit would get.
START_FOLDS = 5
#: Ridge of the five-point regression (on standardised inputs; ~1700 faces). Chosen on the helen-train hold-out
#: (NME mean / median): ridge 10 4.14 / 3.67 %, 100 4.13 / 3.65 %, 1000 4.15 / 3.69 %; without the regression
#: 4.13 / 3.78 %.
POINTS_RIDGE = 100.0
#: Photo augmentations the cascade may also train on (``augment``; ``n_augmented`` extra samples per face, each
#: one augmentation drawn at random): in-plane rotation, a smaller face, blur, contrast and gamma, JPEG artefacts.
AUGMENTATIONS = ("rotate", "scale", "blur", "contrast", "jpeg")
ROTATE_DEGREES = 25.0
SCALE_RANGE = (0.35, 0.8)
BLUR_SIGMA = (0.5, 2.0)
GAIN_RANGE = (0.5, 1.5)
GAMMA_RANGE = (0.7, 1.4)
JPEG_QUALITY = (20, 80)
#: Fewest training faces for a held-out confidence model (``calibrate`` holds that fraction out of the cascade);
#: below, from :data:`MIN_CV_FACES` on, the confidence learns from cross-validated fits of every training face.
MIN_CALIBRATION_FACES = 100
#: Fewest training faces for a cross-validated confidence model, and its folds.
MIN_CV_FACES = 8
CV_FOLDS = 5
#: Spread (log-scale, radians, box widths) of the spoilt detections the confidence model also learns from.
CALIBRATION_SPOILS = (0.12, 0.35)


def train_asm(items: Sequence[LabelledImage] | Sequence[tuple[np.ndarray, np.ndarray]], *,
              scheme: str = DEFAULT_SCHEME,
              progress: ProgressCallback | None = None, **options) -> ActiveShapeModel:
    """Train on labelled images (``LabelledImage`` or ``(image, shape)`` pairs); ``options`` override
    :data:`TRAIN_DEFAULTS` (``detector``: whose detections the start maps and the cascade's starts come from;
    ``n_detect``: on how many training photos the Haar cascades run, 0 for none: they are slow, ~0.3 s a photo,
    while YuNet, ~15 ms, runs on every photo).

    Parameters
    ----------
    items : sequence of LabelledImage or of (image, shape)
        Training photos with their landmarks (pixels, in ``scheme`` or one it derives from); at least two.
    scheme : str, default DEFAULT_SCHEME
        Landmark scheme of the model (a bundled name or a scheme file).
    progress : callable, optional
        ``progress(done, total, message)`` through loading, detection, calibration and the cascade.
    **options
        Keys of :data:`TRAIN_DEFAULTS`: pyramid levels, profile half-length, frame eye distance, PDM variance,
        mirroring, detector, cascade layout and ridge, ``refine`` (False: the classic model alone), ``calibrate``
        (the share of faces held out for the confidence model, from :data:`MIN_CALIBRATION_FACES` faces on; with
        fewer, from :data:`MIN_CV_FACES` on, the confidence learns from :data:`CV_FOLDS`-fold cross-validated fits
        of every face; 0: no confidence), augmentation and the seed.

    Returns
    -------
    ActiveShapeModel
        The PDM, face frame, profile models, start maps and, with ``refine``, the cascade (and a confidence model
        when calibrated: ``info["n_calibration"]`` faces, ``info["calibration_folds"]`` when cross-validated); ``info`` records the options, counts and training time.

    Raises
    ------
    TypeError
        An option not in :data:`TRAIN_DEFAULTS`.
    ValueError
        An unknown detector or augmentation.
    ShapeError
        Fewer than two labelled images, or a shape the scheme cannot take, degenerate or outside its photo.
    ImageError
        A photo that cannot be read.
    """
    unknown = set(options) - set(TRAIN_DEFAULTS)
    if unknown:
        raise TypeError(f"unknown training options: {', '.join(sorted(unknown))}")
    opt = {**TRAIN_DEFAULTS, **options}
    if opt["detector"] not in DETECTORS:
        raise ValueError(f"unknown detector {opt['detector']!r}; use one of {', '.join(DETECTORS)}")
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
    # Detections → start maps, learnt on a subset of the (unmirrored) training photos.
    order = rng.permutation(n_orig)
    records = {name: _detections(name, colour, truths, order if name == "yunet" else order[: opt["n_detect"]],
                                 progress) for name in _detectors(opt["detector"])}
    starts = learn_starts(frame, truths[:n_orig], [g.shape for g in greys[:n_orig]], records, opt["detector"])
    own: dict[int, tuple[SimilarityTransform, np.ndarray]] = {}
    if opt["points_regression"] and starts.points_reference is not None:
        found = _with_mirrors(records.get("yunet", []), n_orig if len(greys) > n_orig else 0,
                              [g.shape[1] for g in greys])
        if len(found) >= 4 * START_FOLDS:
            starts, own = _points_regression(frame, starts, truths, found, n_orig, rng)
    residuals = start_residuals(starts, frame, truths, records[opt["detector"]])
    info = {"n_images": n_orig, "mirror": bool(opt["mirror"]),
            "n_detected": {k: len(v) for k, v in records.items()},
            "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in opt.items()}}
    model = ActiveShapeModel(sch.name, pdm, frame, profiles, None, starts, info)
    def cascade(keep: np.ndarray, n_starts: int, label: str, gen, shape_model=pdm) -> CascadeRegressor:
        small, small_truths = _prescale(frame, sch, [greys[i] for i in keep], truths[keep])
        samples = _sample_starts(frame, small_truths, residuals, n_starts, gen, own=[own.get(int(i)) for i in keep])
        if opt["n_augmented"] and opt["augment"]:
            small, small_truths, extra = _augmented(frame, starts, small, small_truths, opt["augment"],
                                                    opt["n_augmented"], residuals, gen, progress)
            samples += extra
        return CascadeRegressor.train(
            frame, small, small_truths, samples, cells=opt["cells"], grid=opt["grid"], n_bins=opt["n_bins"],
            ridge=opt["ridge"], constrain=lambda s: constrain_shapes(shape_model, s)[0],
            progress=None if progress is None else lambda d, t, m: progress(d, t, f"{label}{m}"))

    found = dict(records[opt["detector"]])
    cal = np.random.default_rng([opt["seed"], 1])  # its own stream: the shipped model is the same without
    if opt["calibrate"] > 0 and opt["refine"] and n_orig >= MIN_CALIBRATION_FACES:
        # The confidence model learns from faces a cascade never saw: a lighter cascade (a third of the starts per
        # face) is trained without a held-out fraction of the faces and their mirrors, those faces are fitted,
        # then the shipped cascade is trained on every face.
        n_held = int(round(opt["calibrate"] * n_orig))
        held = np.sort(cal.choice(n_orig, size=n_held, replace=False))
        out = np.concatenate([held, held + n_orig]) if len(greys) > n_orig else held
        keep = np.setdiff1d(np.arange(len(greys)), out)
        trial = replace(model, refiner=cascade(keep, max(1, opt["n_starts"] // 3), "calibration cascade: ", cal))
        pairs = _calibration_pairs(trial, sch, [colour[i] for i in held], truths[held],
                                   [found.get(int(i)) for i in held], cal, progress, groups=held)
        model = replace(model, confidence=_confidence(*pairs, n_folds=0))
        info["n_calibration"] = n_held
    elif opt["calibrate"] > 0 and n_orig >= MIN_CV_FACES:
        # Too few faces to hold some out: every face is fitted by a model (PDM, profiles, cascade) trained
        # without its fold, from its detection and from spoilt ones, and all those fits teach the confidence.
        k_folds = min(CV_FOLDS, n_orig)
        fold = cal.permutation(n_orig) % k_folds
        features, errors, groups = [], [], []
        for k in range(k_folds):
            held = np.flatnonzero(fold == k)
            out = np.concatenate([held, held + n_orig]) if len(greys) > n_orig else held
            keep = np.setdiff1d(np.arange(len(greys)), out)
            fold_pdm = PointDistributionModel.from_shapes(truths[keep], variance_kept=opt["variance_kept"],
                                                          scheme=sch.name)
            fold_profiles = _train_profiles(sch, frame, [greys[i] for i in keep], truths[keep], opt["n_levels"],
                                            opt["half_length"])
            label = f"confidence fold {k + 1}/{k_folds}: "
            fold_refiner = (cascade(keep, max(1, opt["n_starts"] // 3), label, cal, fold_pdm) if opt["refine"]
                            else None)
            trial = replace(model, pdm=fold_pdm, profiles=fold_profiles, refiner=fold_refiner)
            f, e, g = _calibration_pairs(trial, sch, [colour[i] for i in held], truths[held],
                                         [found.get(int(i)) for i in held], cal, progress, groups=held)
            features += f
            errors += e
            groups += g
        model = replace(model, confidence=_confidence(features, errors, groups, n_folds=k_folds))
        info["n_calibration"] = n_orig
        info["calibration_folds"] = k_folds
    if opt["refine"]:
        model = replace(model, refiner=cascade(np.arange(len(greys)), opt["n_starts"], "", rng))
    info["seconds"] = round(time.perf_counter() - start_time, 2)
    return model


def _confidence(features: list, errors: list, groups: list, n_folds: int) -> ConfidenceModel | None:
    """The confidence model of calibration fits (None when there are too few to learn one)."""
    if len(errors) < 4 * len(FEATURES):
        return None
    return ConfidenceModel.fit(np.array(features), np.array(errors), groups=np.array(groups), n_folds=n_folds)


def _calibration_pairs(model: ActiveShapeModel, sch: LandmarkScheme, images: list, truths: np.ndarray,
                       detections: list, rng, progress, groups) -> tuple[list, list, list]:
    """(features, true NMEs, face of each fit) of fits of faces ``model`` never saw: from their detections as found
    (where the detector missed, the box a user would draw), and (to see failures, rare on these photos) from
    detections spoilt by random similarities, moved off the face, or reduced to a user's box."""
    from engine.fitting.asm_eval import nme

    fitter = AsmFitter(model)
    features, errors, faces = [], [], []
    for j, (image, truth, det, face) in enumerate(zip(images, truths, detections, groups)):
        if progress is not None and j % 10 == 0:
            progress(j, len(images), "confidence calibration")
        truth68 = truth if sch.n_points == 68 else sch.project_to(truth, "ibug68")
        if not np.isfinite(truth68).all():
            continue
        if det is None:
            det = FaceDetection(model.starts.expected_box(model.frame, truth), detector="user")
        eye = float(np.linalg.norm(truth68[36] - truth68[45]))
        trials = [det, FaceDetection(det.box, detector="user")]
        for sigma in CALIBRATION_SPOILS:
            trials.append(_spoilt(det, rng, sigma, eye))
        trials.append(_spoilt(det, rng, 0.0, eye, away=float(rng.uniform(0.8, 1.6))))
        trials.append(FaceDetection(_spoilt(det, rng, CALIBRATION_SPOILS[-1], eye).box, detector="user"))
        for trial in trials:
            try:
                pairs = fitter.candidates(image, trial)
            except (FitError, ShapeError):  # a start spoilt off the photo
                continue
            for r, f in pairs:
                features.append(f)
                errors.append(nme(fitter.to_ibug68(r.shape), truth68))
                faces.append(int(face))
    return features, errors, faces


def _spoilt(det: FaceDetection, rng, sigma: float, eye: float, away: float = 0.0) -> FaceDetection:
    """``det`` moved by a random similarity about its box centre (log-scale, rotation and shift ~ N(0, sigma), the
    shift in box widths), and ``away`` box widths in a random direction."""
    c = det.centre
    s, a = float(np.exp(rng.normal(0, sigma))), float(rng.normal(0, sigma))
    theta = float(rng.uniform(0, 2 * np.pi))
    shift = rng.normal(0, sigma, 2) * det.box[2] + away * det.box[2] * np.array([np.cos(theta), np.sin(theta)])
    t = SimilarityTransform(s, a).compose(SimilarityTransform(1.0, 0.0, tuple(-c)))
    t = SimilarityTransform(1.0, 0.0, tuple(c + shift)).compose(t)
    x, y, w, h = det.box
    q = t(c[None])[0]
    points = None if det.points is None else tuple(map(tuple, t(np.asarray(det.points))))
    eyes = None if det.eyes is None else tuple(map(tuple, t(np.asarray(det.eyes))))
    return FaceDetection((float(q[0] - s * w / 2), float(q[1] - s * h / 2), s * w, s * h), eyes,
                         det.angle + (a if det.points is None else 0.0), points, det.score, det.detector)


def _detectors(default: str) -> tuple[str, ...]:
    """The detectors whose maps a model learns: its default, and Haar (the fallback) besides YuNet."""
    return (default,) if default == "haar" else (default, "haar")


def _detections(name: str, colour: list, truths: np.ndarray, order: np.ndarray,
                progress) -> list[tuple[int, FaceDetection]]:
    """(training index, detection) of the photos in ``order`` where ``name`` found the labelled face."""
    out = []
    for j, i in enumerate(order):
        if progress is not None and j % 25 == 0:
            progress(j, len(order), f"{name} detections")
        if name == "yunet":
            found = [d for d in detect_faces_yunet(colour[i]) if box_holds_face(d.box, truths[i], d.angle)]
            det = found[0] if found else None
        else:
            det = detect_face_haar(colour[i])
        if det is not None and box_holds_face(det.box, truths[i], det.angle):
            out.append((int(i), det))
    return out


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


def augment_photo(grey: np.ndarray, shape: np.ndarray, kind: str, rng) -> tuple[np.ndarray, np.ndarray]:
    """A randomly augmented copy of a float32 grey photo (0–255) and its shape (0-based pixel centres).

    Parameters
    ----------
    grey : ndarray of float32, shape (H, W)
        The photo, grey levels 0–255.
    shape : ndarray, shape (n_points, 2)
        Its landmarks, pixels.
    kind : str
        One of :data:`AUGMENTATIONS`: ``rotate`` (about the shape's centroid, up to ±ROTATE_DEGREES), ``scale``
        (a smaller photo, SCALE_RANGE), ``blur`` (Gaussian, BLUR_SIGMA), ``contrast`` (gamma and gain) or
        ``jpeg`` (re-encoded at JPEG_QUALITY).
    rng : numpy.random.Generator
        Draws the augmentation's amount.

    Returns
    -------
    image : ndarray of float32
        The augmented photo (another size after ``scale``).
    shape : ndarray, shape (n_points, 2)
        The landmarks moved with it.

    Raises
    ------
    ValueError
        An unknown ``kind``.
    """
    if kind == "rotate":
        c = shape.mean(axis=0)
        m = cv2.getRotationMatrix2D((float(c[0]), float(c[1])), float(rng.uniform(-ROTATE_DEGREES, ROTATE_DEGREES)),
                                    1.0)
        out = cv2.warpAffine(grey, m, grey.shape[::-1], flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return out, shape @ m[:, :2].T + m[:, 2]
    if kind == "scale":
        f = float(rng.uniform(*SCALE_RANGE))
        h, w = grey.shape
        nw, nh = max(8, round(w * f)), max(8, round(h * f))
        out = cv2.resize(grey, (nw, nh), interpolation=cv2.INTER_AREA)
        return out, (shape + 0.5) * [nw / w, nh / h] - 0.5
    if kind == "blur":
        return cv2.GaussianBlur(grey, (0, 0), float(rng.uniform(*BLUR_SIGMA))), shape
    if kind == "contrast":
        g = np.clip(grey / 255.0, 0, 1) ** float(rng.uniform(*GAMMA_RANGE)) * 255.0
        mean = float(g.mean())
        return np.clip((g - mean) * float(rng.uniform(*GAIN_RANGE)) + mean, 0, 255).astype(np.float32), shape
    if kind == "jpeg":
        ok, data = cv2.imencode(".jpg", np.clip(grey, 0, 255).astype(np.uint8),
                                [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(*JPEG_QUALITY))])
        return cv2.imdecode(data, cv2.IMREAD_GRAYSCALE).astype(np.float32), shape
    raise ValueError(f"unknown augmentation {kind!r}; use one of {', '.join(AUGMENTATIONS)}")


def _augmented(frame: FaceFrame, starts, greys: list, truths: np.ndarray, kinds, n_per_face: int, residuals, rng,
               progress) -> tuple[list, np.ndarray, list]:
    """Photos and shapes with ``n_per_face`` augmented copies of each appended, and the copies' cascade starts:
    where YuNet finds the face in the copy, one of its real starts there (plus jitter), else a pooled start error."""
    for k in kinds:
        if k not in AUGMENTATIONS:
            raise ValueError(f"unknown augmentation {k!r}; use one of {', '.join(AUGMENTATIONS)}")
    out_g, out_s, samples = list(greys), [t for t in truths], []
    n = len(greys)
    for j in range(n * n_per_face):
        if progress is not None and j % 200 == 0:
            progress(j, n * n_per_face, "augmenting")
        i = j % n
        g, s = augment_photo(greys[i], truths[i], kinds[int(rng.integers(len(kinds)))], rng)
        found = [d for d in detect_faces_yunet(g) if box_holds_face(d.box, s, d.angle)]
        index = len(out_g)
        out_g.append(g)
        out_s.append(s)
        if found:
            options = starts.starts(frame, found[0])
            start = options[int(rng.integers(len(options)))][1]
            c = frame.centre
            jitter = pose_from(float(np.exp(rng.normal(0, 0.03))), float(rng.normal(0, 0.03)), c + rng.normal(0, 1.5, 2),
                               c)
            t = SimilarityTransform.estimate(frame.reference, start).compose(jitter)
            samples.append((index, t(frame.reference)))
        else:
            samples += _sample_starts(frame, np.array([s]), residuals, 1, rng, first_index=index)
    return out_g, np.stack(out_s), samples


def _sample_starts(frame: FaceFrame, truths: np.ndarray, residuals, n_starts: int, rng, first_index: int = 0,
                   own: list | None = None) -> list[tuple[int, np.ndarray]]:
    """Initial shapes for training the cascade: each truth's pose spoilt by a random empirical start error + jitter.

    ``own[i]`` (when given and not None) is face i's own start from its detection, as (pose error, start shape
    aligned to the reference): its first sample starts there, the second from that shape with a random start
    error, the others from the reference shape (as box starts, a user's box and placed points begin: trained only
    from the regression's shapes, the cascade fitted those worse)."""
    c = frame.centre
    starts = []
    for i, s in enumerate(truths, start=first_index):
        t_true = SimilarityTransform.estimate(frame.reference, s)
        mine = None if own is None else own[i - first_index]
        for k in range(n_starts):
            if mine is not None and k == 0:
                e = mine[0]
            elif residuals:
                e = residuals[int(rng.integers(len(residuals)))]
            else:
                e = pose_from(float(np.exp(rng.normal(0, 0.08))), float(rng.normal(0, 0.08)), c + rng.normal(0, 4.0, 2), c)
            jitter = pose_from(float(np.exp(rng.normal(0, 0.03))), float(rng.normal(0, 0.03)), c + rng.normal(0, 1.5, 2), c)
            shape = frame.reference if mine is None or k >= 2 else mine[1]  # box starts begin at the reference
            starts.append((i, t_true.compose(e.compose(jitter))(shape)))
    return starts


def _with_mirrors(records: list[tuple[int, FaceDetection]], n_orig: int, widths: list[int]) -> dict[int, FaceDetection]:
    """Training index → YuNet detection, with each found face's mirrored copy (index + ``n_orig``; 0: no mirrors)."""
    out = {i: d for i, d in records if d.points is not None}
    if n_orig:
        out.update({i + n_orig: mirror_detection(d, widths[i]) for i, d in list(out.items())})
    return out


def _points_regression(frame: FaceFrame, starts, truths: np.ndarray, found: dict[int, FaceDetection], n_orig: int,
                       rng):
    """The start model with its five-point shape regression learnt on every detected face (and mirror), and each
    face's own start as a fit would get it — predicted by a regression fitted without its fold (a face and its
    mirror share one) — as (pose error relative to the truth, start shape aligned to the reference)."""
    index = np.array(sorted(found))
    poses, inputs = zip(*(point_inputs(starts.points_reference, found[int(i)]) for i in index))
    inputs = np.array(inputs)
    targets = np.stack([t.inverse()(truths[i]) for t, i in zip(poses, index)])
    model = PointsRegression.fit(inputs, targets, POINTS_RIDGE)
    fold = rng.integers(START_FOLDS, size=n_orig)[index % n_orig]
    own = {}
    for k in range(START_FOLDS):
        held = fold == k
        part = PointsRegression.fit(inputs[~held], targets[~held], POINTS_RIDGE)
        for j in np.flatnonzero(held):
            i = int(index[j])
            start = poses[j](part.predict(inputs[j][None])[0])
            a = SimilarityTransform.estimate(frame.reference, start)
            t_true = SimilarityTransform.estimate(frame.reference, truths[i])
            own[i] = (t_true.inverse().compose(a), a.inverse()(start))
    return replace(starts, points_regression=model), own
