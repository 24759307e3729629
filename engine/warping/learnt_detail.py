"""Skin detail learnt from a dataset's photos: each expression's mean ratio image in the model's frame (Liu, Shan &
Zhang 2001), learnt by ``mien train-expressions`` and carried onto a synthesis by its landmarks.

**Learning** (:func:`learn_skin_ratios`). The model's frame is a raster on which the model's mean shape lies with
its outer eye corners :data:`RASTER_EYES` pixels apart. For each person with a neutral photo and a photo of the
expression (their landmarks beside them), both are mapped piecewise-affinely onto that raster and their ratio taken
as :func:`engine.warping.ratio_image.expression_ratio` takes a reference's: lightly smoothed grey images, the detail
band only (two photos' light differs at the face's scale), clipped to its range. The people's ratios are averaged
as logarithms (a geometric mean: a pair of identical photos gives exactly 1).

**Synthesis** (:func:`apply_learnt`). The applied movement (the output's shape minus the photo's, in the model
frame) is split by least squares onto each learnt expression's mean movement (``offsets[e] − offsets[neutral]``):
a coefficient per expression, 1 where the output moves as far as that expression's mean, 0 at strength 0, negative
where the photo's own expression is taken off (a smiling photo made sad gets the smile's ratio divided out). The
ratios' logarithms, weighted by these coefficients, are mapped from the raster onto the output by its landmarks
(:func:`engine.warping.ratio_image.warp_values`), left out over the eyes, brows, nose and lips and feathered at the
face's edge as a reference's ratio is (:func:`engine.warping.ratio_image.ratio_weight`), scaled by ``detail`` and
multiplied into the pixels: only the face's hull changes.
"""

from __future__ import annotations

import numpy as np

from engine.constants import NEUTRAL

#: The raster's outer eye corners' distance (pixels): the learnt detail's resolution.
RASTER_EYES = 96.0
#: The raster's margin around the mean shape, over the eyes' distance.
RASTER_MARGIN = 0.25
#: Ridge of the least-squares split of the movement (share of each direction's squared length).
RIDGE = 1e-3


def raster_shape(model) -> tuple[np.ndarray, tuple[int, int]]:
    """The model's mean shape on the learnt detail's raster, and the raster's size.

    Parameters
    ----------
    model : ExpressionModel
        Its ``reference`` (the model frame's mean shape).

    Returns
    -------
    tuple of (ndarray, (int, int))
        ``(n, 2)`` raster pixels, and ``(width, height)``.
    """
    from engine.warping.ratio_image import eyes_distance

    ref = np.asarray(model.reference, float)
    ref = ref * (RASTER_EYES / max(eyes_distance(ref), 1e-9))
    margin = RASTER_MARGIN * RASTER_EYES
    lo = ref.min(axis=0) - margin
    shape = ref - lo
    size = np.ceil(shape.max(axis=0) + margin).astype(int)
    return shape, (int(size[0]), int(size[1]))


def _representatives(model, learnt=()) -> list[str]:
    """One expression id per base the model knows: its strongest learnt intensity, else its strongest."""
    from engine.expressions.expression_ids import base_of

    out: dict[str, str] = {}
    for e in model.expressions:  # EXPRESSIONS order: moderate, then extreme
        if e != NEUTRAL and (e in learnt or out.get(base_of(e)) not in learnt):
            out[base_of(e)] = e
    return list(out.values())


def learn_skin_ratios(model, dataset, progress=None):
    """Each expression's mean ratio image over the dataset's people who have photos of it and of their neutral face.

    Parameters
    ----------
    model : ExpressionModel
        Gives the frame (its mean shape) and the expressions.
    dataset : Dataset
        ``<person>/<expression>`` cells with photos and landmark files.
    progress : ProgressCallback, optional
        Told ``(done, total, what)`` per pair.

    Returns
    -------
    SkinRatios or None
        None when no person has a neutral photo and a photo of another expression (with landmarks).

    Raises
    ------
    ImageError
        A photo that cannot be read (named).
    """
    from engine.expressions.skin_ratios import SkinRatios
    from engine.files.imageio import read_image
    from engine.warping.ratio_image import expression_ratio

    target, (w, h) = raster_shape(model)
    box = (0, 0, w, h)

    def usable(person, expression):
        s = dataset.samples.get((person, expression))
        if s is None or s.image is None or s.landmarks is None:
            return None
        shape = dataset.load_shape(person, expression, allow_missing=True)[0]
        return (s.image, shape) if np.isfinite(shape).all() and shape.shape == target.shape else None

    pairs = []
    for person in dataset.people:
        neutral = usable(person, NEUTRAL)
        if neutral is None:
            continue
        pairs += [(person, e, neutral, cell) for e in model.expressions if e != NEUTRAL
                  for cell in [usable(person, e)] if cell is not None]
    if not pairs:
        return None
    sums: dict[str, np.ndarray] = {}
    counts: dict[str, int] = {}
    images: dict = {}

    def image(path):
        if path not in images:
            images.clear() if len(images) > 4 else None
            images[path] = read_image(path)
        return images[path]

    for k, (person, e, (n_path, n_shape), (e_path, e_shape)) in enumerate(pairs):
        if progress is not None:
            progress(k, len(pairs), f"skin detail {person}/{e}")
        ratio, _ = expression_ratio(image(e_path), e_shape, image(n_path), n_shape, target, box)
        log = np.log(ratio.astype(np.float64))
        sums[e] = sums.get(e, 0.0) + log
        counts[e] = counts.get(e, 0) + 1
    if progress is not None:
        progress(len(pairs), len(pairs), "skin detail")
    expressions = tuple(e for e in model.expressions if e in sums)
    ratios = np.stack([np.exp(sums[e] / counts[e]) for e in expressions]).astype(np.float32)
    return SkinRatios(expressions, ratios, target, tuple(counts[e] for e in expressions))


def coefficients(model, shape: np.ndarray, applied: np.ndarray) -> dict[str, float]:
    """The applied movement split onto each learnt expression's mean movement (least squares, a small ridge).

    Parameters
    ----------
    model : ExpressionModel
        Its ``offsets`` and learnt ``skin``.
    shape : ndarray, shape (n, 2)
        The photo's landmarks (pixels).
    applied : ndarray, shape (n, 2)
        The output's (pixels).

    Returns
    -------
    dict of str to float
        Learnt expression id → coefficient (1: as far as that expression's mean, 0: not at all), the movement
        split onto one direction per base the model knows (its strongest learnt intensity, else its strongest); a
        base's other learnt intensity is not used.
    """
    from engine.expressions.copy_expression import model_frame
    from engine.shapes.procrustes import apply_similarity

    _, x, params = model_frame(model, shape)
    y = apply_similarity(np.asarray(applied, float), *params)
    d = (y - x).ravel()
    # every base's direction takes its share (else a sad movement would read as a little less smile): one per base
    # (its moderate and extreme move alike), a learnt one where there is one; the learnt ones' coefficients are kept
    known = _representatives(model, model.skin.expressions)
    index = {e: i for i, e in enumerate(model.expressions)}
    n0 = model.offsets[index[NEUTRAL]]
    a = np.stack([model.offsets[index[e]] - n0 for e in known], axis=1)  # (2n, m)
    gram = a.T @ a
    c = np.linalg.solve(gram + RIDGE * np.diag(np.diag(gram)), a.T @ d)
    return {e: float(v) for e, v in zip(known, c) if e in model.skin.expressions}


def apply_learnt(image: np.ndarray, origin, shape: np.ndarray, applied: np.ndarray, model, parts,
                 detail: float = 1.0) -> None:
    """Multiply the learnt expression ratios the movement ``shape`` → ``applied`` calls for into ``image`` in place.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        The warped skin (a crop of the output at ``origin``).
    origin : (int, int)
        The crop's top-left corner in the output's pixels.
    shape, applied : ndarray, shape (n, 2)
        The photo's and the output's landmarks (the output's pixels).
    model : ExpressionModel
        With learnt ``skin``.
    parts : FaceParts
        The scheme's parts (the openings left out).
    detail : float, default 1.0
        Scales the detail (0: nothing).
    """
    from engine.warping.ratio_image import (apply_ratio, eyes_distance, face_box, feature_polygons, ratio_weight,
                                            warp_values)

    if detail <= 0 or model.skin is None:
        return
    c = coefficients(model, shape, applied)
    if max((abs(v) for v in c.values()), default=0.0) < 1e-3:
        return
    skin = model.skin
    log = sum(v * np.log(skin.ratio(e)) for e, v in c.items())
    target = np.asarray(applied, float) - np.asarray(origin, float)
    box = face_box(target, image.shape)
    if box[2] - box[0] < 2 or box[3] - box[1] < 2:
        return
    warped, inside = warp_values(log.astype(np.float32), skin.shape, target, box)
    warped[~inside] = 0.0
    weight = ratio_weight(inside, feature_polygons(target, parts), box, eyes_distance(target))
    apply_ratio(image, np.exp(warped).astype(np.float32), weight, box, detail)
