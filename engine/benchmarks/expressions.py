"""``mien bench expressions``: the cost of ``eval-expressions`` on many synthetic people (default 2,000).

The people come from the bundled face78 model: person vectors drawn from its prior, every expression rebuilt from
the HOSVD, each shape moved by its own expression deviation (the model's deviation covariances), 1 % point noise
and a random pose; each person shows neutral and three base expressions (moderate and extreme) as most CK+ people
do, one in fifty shows all 13. The evaluation is the CLI's (:func:`engine.expressions.expression_eval.evaluate_shapes`,
10 folds by default). Reports wall and CPU seconds, the figures, the load and the machine's floor (one full-frame
``cv2.remap`` of 1 MP, median of 5).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from engine.constants import N_EXPRESSIONS

HELP = "time eval-expressions on N synthetic people (default 2000, 10 folds)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options: number of people, folds.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The benchmark's sub-parser of ``mien bench``.
    """
    p.add_argument("--people", type=int, default=2000, help="synthetic people (default 2000)")
    p.add_argument("--folds", type=int, default=10, help="cross-validation folds (default 10)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the synthetic people")


def synthetic_people(n_people: int, seed: int = 0, complete_every: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """(shapes (m, 13, 78, 2) in pixels, NaN where unobserved; observed mask (m, 13)) drawn from the bundled model.

    Parameters
    ----------
    n_people : int
        People to draw.
    seed : int, default 0
        Seed of the random generator (the same seed gives the same people).
    complete_every : int, default 50
        Every this many people (from the first) shows all 13 expressions.

    Returns
    -------
    tensor : ndarray, shape (n_people, 13, 78, 2)
        Shapes in pixels (eye distance about 100 px, random pose), NaN where unobserved.
    observed : ndarray of bool, shape (n_people, 13)
        Which shapes each person shows: neutral and three base expressions (both intensities), or all 13.
    """
    from engine.expressions.expression import load_default_expression_model

    model = load_default_expression_model()
    rng = np.random.default_rng(seed)
    chol = np.linalg.cholesky(model.prior_cov)
    u = model.prior_mean + rng.standard_normal((n_people, len(model.prior_mean))) @ chol.T
    x = model.person_shapes(u).reshape(n_people, N_EXPRESSIONS, -1)  # (m, 13, 2n) model frame
    dev = model.deviations.deviation_factors  # (13, l, r)
    z = rng.standard_normal((n_people, N_EXPRESSIONS, dev.shape[2]))
    x = x + np.einsum("dl,elr,ier->ied", model.basis, dev, z)
    x = x.reshape(n_people, N_EXPRESSIONS, -1, 2)
    from engine.shapes.scheme import load_scheme

    a, b = load_scheme("face78").normalisation
    eye = np.linalg.norm(x[:, :, a] - x[:, :, b], axis=-1)
    x = x + rng.normal(scale=0.01, size=x.shape) * eye[..., None, None]
    observed = np.zeros((n_people, N_EXPRESSIONS), bool)
    observed[:, 0] = True
    for i in range(n_people):
        for base in rng.choice(6, 3, replace=False):
            observed[i, 1 + 2 * base: 3 + 2 * base] = True
    observed[::complete_every] = True
    # Pose: eye distance ~100 px, rotation ±0.2 rad, anywhere in a 640×490 frame.
    pose = (100.0 / eye) * rng.uniform(0.8, 1.25, eye.shape) * np.exp(1j * rng.uniform(-0.2, 0.2, eye.shape))
    shift = rng.uniform(200, 400, eye.shape) + 1j * rng.uniform(150, 300, eye.shape)
    p = pose[..., None] * (x[..., 0] + 1j * x[..., 1]) + shift[..., None]
    out = np.stack([p.real, p.imag], axis=-1)
    out[~observed] = np.nan
    return out, observed


def _floor_ms() -> float:
    """Median of 5 full-frame ``cv2.remap`` calls at 1 MP (the machine's own speed, to compare runs)."""
    import cv2

    img = np.zeros((1000, 1000, 3), np.uint8)
    mx, my = np.meshgrid(np.arange(1000, dtype=np.float32), np.arange(1000, dtype=np.float32))
    times = []
    for _ in range(5):
        t = time.perf_counter()
        cv2.remap(img, mx, my, cv2.INTER_LINEAR)
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def run(args: argparse.Namespace) -> dict:
    """Generate the people, evaluate, return timings and figures.

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    dict
        Load averages at start and end, ``floor_remap_1mp_ms``, ``people``, ``folds``, ``wall_s``, ``cpu_s``,
        ``pairs`` and the NME per method ``from_neutral_METHOD`` / ``from_any_METHOD``.
    """
    from engine.expressions.expression_eval import evaluate_shapes
    from engine.progress import text_progress
    from engine.shapes.scheme import load_scheme

    out: dict = {"load_average_1min": os.getloadavg()[0], "floor_remap_1mp_ms": _floor_ms()}
    tensor, observed = synthetic_people(int(args.people), int(args.seed))
    scheme = load_scheme("face78")
    measured = np.zeros(scheme.n_points, bool)
    measured[:68] = True  # as on CK+: face78's derived points are not measured
    t0, c0 = time.perf_counter(), time.process_time()
    result = evaluate_shapes(tensor, observed, scheme, measured=measured, folds=args.folds,
                             progress=text_progress("bench expressions", sys.stderr))
    out.update(people=int(args.people), folds=result["folds"], wall_s=time.perf_counter() - t0,
               cpu_s=time.process_time() - c0, pairs=result["n_pairs"]["from_any"])
    for key in ("from_neutral", "from_any"):
        for method, v in result[key].items():
            out[f"{key}_{method}"] = v
    out["load_average_1min_end"] = os.getloadavg()[0]
    return out
