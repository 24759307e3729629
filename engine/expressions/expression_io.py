"""Reading an expression-model file: the versioned ``.npz`` + JSON that :meth:`ExpressionModel.save
<engine.expressions.expression.ExpressionModel.save>` writes, every array checked for shape and consistency (a
foreign, corrupt or tampered file is one :class:`~engine.errors.ModelError` line, never a traceback; no pickle)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from engine.errors import DatasetError, ModelError, SchemeError, reason
from engine.expressions.deviations import Deviations
from engine.expressions.expression_ids import check_expressions
from engine.files.model_io import load_model, meta_info, require, require_spread
from engine.shapes.pdm import PointDistributionModel
from engine.shapes.scheme import LandmarkScheme, bundled_schemes, require_scheme

KIND = "expression"


def read_expression_model(path: str | Path, scheme: str | None = None) -> tuple:
    """The fields of an :class:`~engine.expressions.expression.ExpressionModel`, in its constructor's order, read
    from a file its ``save`` wrote.

    Parameters
    ----------
    path : str or Path
        The model file.
    scheme : str, optional
        Scheme name the model must be for; None accepts any.

    Returns
    -------
    tuple
        ``(scheme, people, imputed, pdm, reference, feature_mean, basis, offsets, core, person_factor,
        expression_factor, feature_factor, prior_mean, prior_cov, noise, deviations, regularisation,
        align_indices, info, expressions, skin)``; ``skin`` the learnt skin detail
        (:class:`~engine.expressions.skin_ratios.SkinRatios`) or None.

    Raises
    ------
    ModelError
        Missing, foreign, corrupt, tampered or inconsistent file, or the wrong scheme.
    """
    meta, arrays = load_model(path, KIND, scheme=scheme)
    try:
        people = tuple(str(p) for p in meta["people"])
        n = int(meta["n_points"])
        noise = float(meta["noise"])
        reg = {k: float(meta["regularisation"][k])
               for k in ("paper", "deviation_scale", "identity_shrinkage", "deviation_shrinkage")}
        try:
            expressions = check_expressions([str(e) for e in meta["expressions"]])
        except DatasetError as exc:
            raise ModelError(f"{path}: bad expression list ({exc})") from None
        if list(expressions) != [str(e) for e in meta["expressions"]]:
            raise ModelError(f"{path}: expression list out of order (tampered or corrupt)")
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{path}: malformed expression-model metadata ({reason(exc)})") from None
    m, d2, ne = len(people), 2 * n, len(expressions)
    ref = require(arrays, path, "reference", (n, 2))
    fmean = require(arrays, path, "feature_mean", (d2,))
    basis = require(arrays, path, "basis", (d2, None))
    offsets = require(arrays, path, "offsets", (ne, d2))
    core = require(arrays, path, "core", (None, None, None))
    rp, re_, rf = core.shape
    up = require(arrays, path, "person_factor", (m, rp))
    ue = require(arrays, path, "expression_factor", (ne, re_))
    uf = require(arrays, path, "feature_factor", (basis.shape[1], rf))
    mu = require(arrays, path, "prior_mean", (rp,))
    cov = require(arrays, path, "prior_cov", (rp, rp))
    imputed = require(arrays, path, "imputed", (m, ne))
    idx = require(arrays, path, "align_indices", (None,))
    nf = basis.shape[1]
    ident = require(arrays, path, "dev_identity_factor", (nf, None))
    dev = Deviations(require(arrays, path, "dev_neutral_mean", (nf,)), require(arrays, path, "dev_means", (ne, nf)),
                     ident, require(arrays, path, "dev_deviation_factors", (ne, nf, ident.shape[1])),
                     require(arrays, path, "dev_beta", (ne, ne)))
    pdm = PointDistributionModel.from_arrays(arrays, meta, path, prefix="pdm_")
    scheme = _model_scheme(meta, path, n)
    if pdm.n_points != n or imputed.dtype != bool or idx.dtype.kind not in "iu" or \
            (idx.size and (idx.min() < 0 or idx.max() >= n)):
        raise ModelError(f"{path}: inconsistent expression-model arrays (tampered or corrupt)")
    require_spread(ref[np.unique(idx)], path, "alignment points")  # else the user's face.pts would be blamed
    for name, u in (("person", up), ("expression", ue), ("feature", uf), ("feature basis", basis)):
        if not np.allclose(u.T @ u, np.eye(u.shape[1]), atol=1e-6):
            raise ModelError(f"{path}: {name} factor is not orthonormal (tampered or corrupt)")
    if not (noise > 0 and np.isfinite(noise)) or not all(np.isfinite(v) and v >= 0 for v in reg.values()) \
            or reg["paper"] <= 0 or reg["deviation_scale"] <= 0:
        raise ModelError(f"{path}: bad noise or regularisation values")
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise ModelError(f"{path}: prior covariance is not positive definite (tampered or corrupt)") from None
    from engine.expressions.skin_ratios import SkinRatios

    skin = SkinRatios.from_record(meta, arrays, path, n, expressions)
    return (scheme, people, imputed, pdm, ref, fmean, basis, offsets, core, up, ue, uf, mu, cov, noise, dev, reg,
            idx.astype(int), meta_info(meta, path), expressions, skin)


def _model_scheme(meta: dict, path, n_points: int) -> LandmarkScheme:
    """The scheme a model file carries (``scheme_definition``); a file from before models carried it names a
    bundled one, or is refused saying to retrain it."""
    if "scheme_definition" in meta:
        try:
            scheme = LandmarkScheme.from_dict(meta["scheme_definition"])
        except SchemeError as exc:
            raise ModelError(f"{path}: the model's scheme is unusable ({exc})") from None
        if scheme.n_points != n_points or scheme.name != str(meta.get("scheme")):
            raise ModelError(f"{path}: the model's scheme {scheme.name!r} ({scheme.n_points} points) does not match "
                             f"the model ({meta.get('scheme')!r}, {n_points} points)")
        return scheme
    if str(meta.get("scheme")) not in bundled_schemes():
        raise ModelError(f"{path}: an older expression model that names scheme {meta.get('scheme')!r} without "
                         f"carrying it, and this Mien has no such scheme; retrain it with `mien train-expressions`")
    return require_scheme(meta, path, n_points)
