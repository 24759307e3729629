"""Expression decomposition (Yu & Li 2006): a person × expression × feature tensor of PCA shape vectors, HOSVD.

Training (:meth:`ExpressionModel.from_dataset`):

1. every observed shape is moved into the *model frame* (similarity onto the PDM mean, estimated on the scheme's
   stable points) and described by its PCA coordinates (``feature = Bᵀ (x − x̄)``);
2. the tensor ``A`` (people × 13 × features), centred per expression, has holes where a person lacks an expression
   (CK+); they are filled by person mean + expression mean, then refilled from the truncated-HOSVD reconstruction
   until it settles (``imputed`` says which cells were filled);
3. ``A ≈ S ×1 U_person ×2 U_expr ×3 U_feat``; with ``T = S ×2 U_expr ×3 U_feat`` each person is a row vector ``u``
   and shape ``e`` is ``x̄ + B (m_e + T_eᵀ u)``;
4. a person vector from one shape is the MAP estimate under a Gaussian prior learned from the training people's rows
   of ``U_person`` (mean μ, covariance C) with isotropic noise ``λ σ²``; ``λ`` is cross-validated over the
   training people and recorded;
5. for ``transfer``, :class:`Deviations`: a Gaussian model of identity and of each person's deviation from the mean
   expression displacement, whose prior scale is cross-validated too.

Synthesis (:meth:`ExpressionModel.target_shape`): ``paper`` rebuilds the target from the person vector (the paper's
method); ``transfer`` (default) keeps the observed shape and moves it by the predicted displacement: the source's
own expression (posterior mean) is taken off, the target's mean displacement added. Strengths follow
:mod:`engine.expressions.strength`, blends add displacements, the result is clamped to the PDM (only the parameters
beyond ``±3√λ_j`` move) and aligned back onto the source on its stable points.

The array-level training (steps 1–4 and the cross-validation) is :mod:`engine.expressions.expression_training`,
the statistics of step 5 :mod:`engine.expressions.deviations`, reading a model file
:mod:`engine.expressions.expression_io`; this module holds the model they build.
"""


from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache, cached_property
from pathlib import Path

import numpy as np

import resources
from engine.constants import BASE_EXPRESSIONS, EXPRESSIONS, INTENSITIES
from engine.errors import DatasetError, MienError, ModelError, ShapeError
from engine.expressions.deviations import Deviations, transfer_predictions
from engine.expressions.expression_ids import EXPR_INDEX, N0, base_of, check_expressions  # noqa: F401 (re-exported)
from engine.expressions.expression_training import (  # noqa: F401 (DEFAULT_OPTIONS, impute_tensor: re-exported)
    DEFAULT_OPTIONS, ImputationStart, TensorFit, alignment_points, check_tensor, cross_validate, fit_tensor,
    impute_tensor, resolve_options)
from engine.expressions.expression_io import KIND, read_expression_model
from engine.files.model_io import save_model
from engine.progress import ProgressCallback
from engine.shapes.dataset import Dataset
from engine.shapes.pdm import PointDistributionModel
from engine.shapes.procrustes import align_batch, apply_similarity, similarity_params
from engine.shapes.scheme import LandmarkScheme
from engine.expressions.strength import strength_weights
from engine.shapes.validation import check_expression, check_mode, check_nondegenerate, check_shape, check_targets



# ----------------------------------------------------------------------------------------------------------------
# The model


@dataclass(frozen=True, eq=False)
class ExpressionModel:
    """A trained person × expression decomposition of landmark shapes, with its PDM for clamping.

    The model knows the expressions its data set had (``expressions``: neutral and at least one other, canonical
    order); every per-expression array has one row per known expression. It carries its whole landmark scheme, so it
    loads and synthesises where that scheme is not bundled.
    """

    scheme: LandmarkScheme
    people: tuple[str, ...]
    imputed: np.ndarray  # (n_people, k) bool: cells filled by imputation
    pdm: PointDistributionModel
    reference: np.ndarray  # (n_points, 2) model frame (= PDM mean)
    feature_mean: np.ndarray  # (2 n_points,)
    basis: np.ndarray  # (2 n_points, n_features) orthonormal PCA basis of the feature vectors
    offsets: np.ndarray  # (k, 2 n_points) each expression's shape at the mean person (model frame, flattened)
    core: np.ndarray  # (r_person, r_expr, r_feat)
    person_factor: np.ndarray  # (n_people, r_person)
    expression_factor: np.ndarray  # (k, r_expr)
    feature_factor: np.ndarray  # (n_features, r_feat)
    prior_mean: np.ndarray  # (r_person,)
    prior_cov: np.ndarray  # (r_person, r_person)
    noise: float  # σ²: mean variance per feature of the centred observed cells (λ scales it)
    deviations: Deviations  # Gaussian identity/deviation statistics for ``transfer``
    regularisation: Mapping[str, float]  # "paper": λ; "deviation_scale", "identity_shrinkage", "deviation_shrinkage"
    align_indices: np.ndarray  # points that fix the model frame (stable points), or all points if empty
    info: Mapping  # training record: options, cross-validation errors, imputation iterations
    expressions: tuple[str, ...] = EXPRESSIONS  # the k expressions the model knows, neutral first
    skin: "SkinRatios | None" = None  # learnt skin detail (engine.expressions.skin_ratios), from photos; None: none

    # -- construction -------------------------------------------------------------------------------------------

    @classmethod
    def from_dataset(cls, dataset: Dataset, *, progress: ProgressCallback | None = None,
                     **options) -> "ExpressionModel":
        """Train on a ``<person>/<expression>`` dataset (incomplete data are imputed; λ cross-validated).

        Parameters
        ----------
        dataset : Dataset
            The training data; its scheme becomes the model's.
        progress : ProgressCallback, optional
            Called as ``progress(done, total, message)`` per stage and cross-validation fold.
        **options
            Training options (:data:`DEFAULT_OPTIONS`).

        Returns
        -------
        ExpressionModel
            The model, knowing the expressions the dataset shows.

        Raises
        ------
        DatasetError
            The data cannot train a model (:meth:`Dataset.check_trainable`).
        MienError
            Unknown or bad options.
        """
        resolve_options(options)
        dataset.check_trainable()
        tensor, observed, people = dataset.shape_tensor()
        present = observed.any(axis=0)  # the model knows the expressions the data set has
        return cls.from_tensor(tensor[:, present], observed[:, present], dataset.scheme, people, progress=progress,
                               expressions=[e for e, p in zip(EXPRESSIONS, present) if p], **options)

    @classmethod
    def from_tensor(cls, tensor: np.ndarray, observed: np.ndarray, scheme: LandmarkScheme | str,
                    people: Sequence[str] | None = None, *, progress: ProgressCallback | None = None,
                    expressions: Sequence[str] | None = None, **options) -> "ExpressionModel":
        """Train on shapes ``(n_people, k, n_points, 2)`` of ``expressions`` (default all 13; neutral and at least
        one other, each shown by someone), NaN where ``observed`` is False.

        Parameters
        ----------
        tensor : ndarray, shape (n_people, k, n_points, 2)
            Shapes, pixel (x, y) in each photo's frame; NaN where unobserved.
        observed : ndarray of bool, shape (n_people, k)
            Which cells are data.
        scheme : LandmarkScheme or str
            The shapes' scheme (or a bundled name / scheme file).
        people : sequence of str, optional
            Person names; None: ``p000``, ``p001`` ….
        progress : ProgressCallback, optional
            Called as ``progress(done, total, message)`` per stage and cross-validation fold.
        expressions : sequence of str, optional
            The k expression ids of the tensor's columns, any order; None: all 13.
        **options
            Training options (:data:`DEFAULT_OPTIONS`).

        Returns
        -------
        ExpressionModel
            The model (expressions in canonical order).

        Raises
        ------
        DatasetError
            Wrong tensor or mask shape, a bad expression list, NaN in observed cells, fewer than two people, an
            expression nobody shows, or not one name per person.
        MienError
            Unknown or bad options.
        """
        opts = resolve_options(options)
        scheme, tensor, observed, expressions = check_tensor(tensor, observed, scheme, expressions)
        people = tuple(people) if people is not None else tuple(f"p{i:03d}" for i in range(len(tensor)))
        if len(people) != len(tensor):
            raise DatasetError(f"{len(people)} person names for {len(tensor)} people")
        cv = opts["regularisation"] is None
        total = 2 + (int(opts["cv_folds"]) if cv else 0)
        if progress is not None:
            progress(0, total, "point distribution model")
        pdm = PointDistributionModel.from_shapes(tensor[observed], scheme=scheme.name)
        if progress is not None:
            progress(1, total, "imputation and HOSVD")
        fit = fit_tensor(tensor, observed, scheme, pdm.mean, opts, None, expressions)
        if cv:
            # The cross-validation's trainings (subsets of these people) start their imputation from this one's fill:
            # nearer where they end than person + expression means, and nothing from outside these people.
            inner = ImputationStart(pdm.mean, fit.offsets[None] + fit.filled @ fit.basis.T, expressions)
            record = cross_validate(tensor, observed, scheme, pdm.mean, opts, progress, 1, total, inner, expressions)
            reg = {"paper": record["paper"], "deviation_scale": record["deviation_scale"]}
        else:
            record = {}
            reg = {"paper": float(opts["regularisation"]), "deviation_scale": float(opts["deviation_scales"][0])}
        reg.update(identity_shrinkage=float(opts["identity_shrinkage"]),
                   deviation_shrinkage=float(opts["deviation_shrinkage"]))
        info = {"options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in opts.items()},
                "imputation_iterations": fit.n_iter, "cross_validation": record}
        idx = alignment_points(scheme)
        model = cls(scheme, people, ~observed, pdm, fit.reference, fit.feature_mean, fit.basis, fit.offsets,
                    fit.core, fit.factors[0], fit.factors[1], fit.factors[2], fit.prior_mean, fit.prior_cov,
                    float(fit.noise), fit.deviations, reg, np.asarray([] if idx is None else idx, dtype=int), info,
                    expressions)
        if progress is not None:
            progress(total, total, "done")
        return model

    # -- precomputation (cached per model: target_shape is called on every slider move) ------------------------------

    @property
    def n_points(self) -> int:
        """Number of landmarks of the model's scheme."""
        return self.reference.shape[0]

    @cached_property
    def _fit(self) -> TensorFit:
        return TensorFit(self.reference, self.feature_mean, self.basis, np.zeros((0, len(self.expressions), 0)), self.core,
                    (self.person_factor, self.expression_factor, self.feature_factor), self.prior_mean,
                    self.prior_cov, self.noise, 0, self.offsets, self.deviations)

    @cached_property
    def _maps(self) -> np.ndarray:
        return self._fit.person_maps  # (13, 2n, rp)

    @cached_property
    def _paper_estimator(self) -> tuple[np.ndarray, np.ndarray]:
        return self._fit.estimators(self.regularisation["paper"])

    @cached_property
    def _gains(self) -> np.ndarray:
        r = self.regularisation
        return self.deviations.gains(r["identity_shrinkage"], r["deviation_shrinkage"], r["deviation_scale"])

    @cached_property
    def _idx(self):
        return self.align_indices if len(self.align_indices) else None

    @property
    def _scheme(self) -> LandmarkScheme:
        return self.scheme

    @cached_property
    def _index(self) -> dict[str, int]:
        return {e: k for k, e in enumerate(self.expressions)}

    @property
    def bases(self) -> tuple[str, ...]:
        """The base expressions the model knows (at least one of their intensities), in canonical order."""
        return tuple(b for b in BASE_EXPRESSIONS if self.intensities(b))

    @property
    def base_expressions(self) -> tuple[str, ...]:
        """:attr:`bases` by the name main's ``gui.synthesis_state`` asks for (the gui branch reads ``bases``)."""
        return self.bases

    def intensities(self, base: str) -> tuple[str, ...]:
        """Which of ``moderate`` and ``extreme`` the model knows for ``base`` (empty: not this base at all).

        Parameters
        ----------
        base : str
            Base expression, e.g. ``"happy"``.

        Returns
        -------
        tuple of str
            ``("moderate", "extreme")``, one of them, or empty.
        """
        return tuple(i for i in INTENSITIES if f"{base}-{i}" in self._index)

    def check_expression(self, expression: str, what: str = "expression") -> str:
        """``expression`` if the model knows it, else :class:`MienError` listing the ones it knows.

        Parameters
        ----------
        expression : str
            Expression id.
        what : str, default "expression"
            What it is, for the message.

        Returns
        -------
        str
            ``expression`` unchanged.

        Raises
        ------
        MienError
            Not an expression id, or one the model was not trained on.
        """
        check_expression(expression)
        if expression not in self._index:
            raise MienError(f"the model knows no {what} {expression!r}; it was trained on: "
                            f"{', '.join(self.expressions)}")
        return expression

    # -- inference -------------------------------------------------------------------------------------------------

    def _normalise(self, shape: np.ndarray) -> tuple[np.ndarray, tuple]:
        """Shape (n, 2) moved into the model frame (flattened), and the similarity parameters that did it."""
        params = similarity_params(shape, self.reference, self._idx)
        return apply_similarity(shape, *params).reshape(-1), params

    def _check_input(self, shape, expression: str) -> np.ndarray:
        self.check_expression(expression, "source expression")
        return check_nondegenerate(self.scheme.complete_shape(shape, f"{self.scheme.name} shape"))

    def person_vector(self, shape: np.ndarray, expression: str) -> np.ndarray:
        """MAP person vector (HOSVD person mode, Gaussian prior) of an image-frame ``shape`` showing ``expression``.

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Complete shape, pixel (x, y) (or of a scheme it derives from).
        expression : str
            The expression ``shape`` shows.

        Returns
        -------
        ndarray, shape (r_person,)
            The person vector.

        Raises
        ------
        ShapeError
            Malformed, incomplete or degenerate shape.
        MienError
            An expression the model does not know.
        """
        shape = self._check_input(shape, expression)
        x, _ = self._normalise(shape)
        K, k = self._paper_estimator
        e = self._index[expression]
        return K[e] @ x + k[e]

    def cell_shapes(self) -> np.ndarray:
        """(n_people, k, n_points, 2) the model's shape for every training cell (model frame); imputed ones included."""
        return self.person_shapes(self.person_factor)

    def person_shapes(self, u: np.ndarray) -> np.ndarray:
        """Every known expression of HOSVD person vectors ``u`` (..., r_person): shapes (..., k, n_points, 2), model
        frame.

        Parameters
        ----------
        u : ndarray, shape (..., r_person)
            Person vectors.

        Returns
        -------
        ndarray, shape (..., k, n_points, 2)
            Shapes in the model frame.
        """
        u = np.asarray(u, dtype=float)
        out = np.einsum("edp,...p->...ed", self._maps, u) + self.offsets
        return out.reshape(u.shape[:-1] + (len(self.expressions), -1, 2))

    def to_model_frame(self, shape: np.ndarray) -> np.ndarray:
        """An image-frame shape moved into the model frame (similarity on the stable points).

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Finite shape, pixel (x, y).

        Returns
        -------
        ndarray, shape (n_points, 2)
            The shape in the model frame.

        Raises
        ------
        ShapeError
            Wrong point count, NaN or inf.
        """
        return self._normalise(check_shape(shape, self.n_points))[0].reshape(-1, 2)

    def _model_frame_all(self, x: np.ndarray, e: int, mode: str) -> np.ndarray:
        """(k, 2n) every known expression of the person in model-frame shape ``x`` (showing ``e``)."""
        if mode == "paper":
            K, k = self._paper_estimator
            return self._maps @ (K[e] @ x + k[e]) + self.offsets
        f = self.basis.T @ (x - self.feature_mean)
        return x + (transfer_predictions(self.deviations, self._gains, f, e) - f) @ self.basis.T

    def rebuild(self, shape: np.ndarray, expression: str, mode: str = "paper") -> np.ndarray:
        """The shapes ``(k, n_points, 2)`` of every expression the model knows (:attr:`expressions`) for the person in
        ``shape`` (showing ``expression``), in its frame.

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Complete shape, pixel (x, y).
        expression : str
            The expression ``shape`` shows.
        mode : str, default "paper"
            ``"paper"`` (from the person vector) or ``"transfer"`` (the observed shape moved).

        Returns
        -------
        ndarray, shape (k, n_points, 2)
            One shape per :attr:`expressions`, in ``shape``'s frame, unclamped.

        Raises
        ------
        ShapeError
            Malformed, incomplete or degenerate shape.
        MienError
            An unknown expression or mode.
        """
        shape = self._check_input(shape, expression)
        mode = check_mode(mode)
        x, (z, ca, cb) = self._normalise(shape)
        out = self._model_frame_all(x, self._index[expression], mode).reshape(len(self.expressions), -1, 2)
        return apply_similarity(out, 1.0 / z, cb, ca)

    def target_shape(self, shape: np.ndarray, source: str, targets: Mapping[str, float], *, mode: str = "transfer",
                     clamp: bool = True) -> np.ndarray:
        """``shape`` (showing ``source``) moved to the blend ``targets`` {base: strength}, in ``shape``'s frame.

        Each base expression contributes its Lagrange-interpolated displacement from the person's neutral shape; the
        displacements add up. Strengths above 1 extrapolate, then the PDM clamp keeps the shape plausible.

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Complete shape, pixel (x, y) (or of a scheme it derives from).
        source : str
            The expression ``shape`` shows.
        targets : mapping of str to float
            Base expression to strength 0 … 1.5 (0 neutral, ½ moderate, 1 extreme); empty: the person's neutral shape.
        mode : str, default "transfer"
            ``"transfer"`` or ``"paper"``.
        clamp : bool, default True
            Clamp to the PDM (each mode's limit widened to the source's own ``|b_j|``).

        Returns
        -------
        ndarray, shape (n_points, 2)
            The target shape in ``shape``'s frame (aligned back onto it on the stable points).

        Raises
        ------
        ShapeError
            Malformed, incomplete or degenerate shape.
        MienError
            An unknown expression, base or mode, a strength out of range, or a base the model does not know.
        """
        shape = self._check_input(shape, source)
        mode = check_mode(mode)
        weights = self._weights([targets])
        return self._targets(shape[None], np.array([self._index[source]]), weights, mode, clamp)[0]

    def target_shapes(self, shapes: np.ndarray, sources: Sequence[str], targets: Sequence[Mapping[str, float]], *,
                      mode: str = "transfer", clamp: bool = True) -> np.ndarray:
        """Batched :meth:`target_shape` (the same computation): row ``k`` moves ``shapes[k]``, showing
        ``sources[k]``, to the blend ``targets[k]``.

        Parameters
        ----------
        shapes : ndarray, shape (B, n_points, 2)
            Complete shapes of the model's scheme, pixel (x, y), each in its own image frame.
        sources : sequence of str
            The B expression ids the shapes show.
        targets : sequence of mapping of str to float
            The B blends {base expression: strength}.
        mode : str, default "transfer"
            As for :meth:`target_shape`.
        clamp : bool, default True
            As for :meth:`target_shape`.

        Returns
        -------
        ndarray, shape (B, n_points, 2)
            The target shapes, each in its input's frame.

        Raises
        ------
        ShapeError
            ``shapes`` not ``(B, n_points, 2)`` or not finite.
        MienError
            Not one source and one blend per shape, or an unknown expression, base, strength or mode.
        """
        arr = np.asarray(shapes, dtype=float)
        if arr.ndim != 3 or arr.shape[1:] != (self.n_points, 2):
            raise ShapeError(f"shapes must be (B, {self.n_points}, 2), got {arr.shape}")
        if len(sources) != len(arr) or len(targets) != len(arr):
            raise MienError(f"{len(arr)} shapes need as many sources and targets ({len(sources)}, {len(targets)})")
        if not np.isfinite(arr).all():
            raise ShapeError("shapes contain NaN or inf")
        e = np.array([self._index[self.check_expression(src, "source expression")] for src in sources], dtype=int)
        return self._targets(arr, e, self._weights(targets), check_mode(mode), clamp)

    def _blend_weights(self, blends: Sequence[Mapping[str, float]]) -> np.ndarray:
        """(B, k) weights of each blend on the moderate and extreme cells of its base expressions: the Lagrange
        weights through neutral, moderate and extreme (:func:`engine.expressions.strength.strength_weights`, linear
        through neutral and the one intensity the model knows of a base)."""
        return self._weights(blends)[0]

    def _weights(self, blends: Sequence[Mapping[str, float]]) -> tuple[np.ndarray, np.ndarray]:
        """(B, k) blend weights (:meth:`_blend_weights`) and (B, m, k) the weights of each blend's base expressions
        one at a time at ``min(s, 1)`` (:meth:`_clamp`'s references), NaN rows padding a blend of fewer than ``m``
        bases (an empty blend, the person's neutral face, has no reference: it is clamped as the source allows)."""
        w = np.zeros((len(blends), len(self.expressions)))
        singles: list[list[np.ndarray]] = []
        rows: dict = {}  # a batch repeats few distinct blends: validate and weigh each once
        for k, targets in enumerate(blends):
            key = tuple(targets.items()) if isinstance(targets, Mapping) else id(targets)
            if key not in rows:
                row = np.zeros(len(self.expressions))
                own = []
                for base, s in check_targets(targets).items():  # an empty blend is the person's neutral face
                    known = self.intensities(base)
                    if not known:
                        raise MienError(f"the model knows no {base!r} expression; it knows: "
                                        f"{', '.join(self.bases)} (and neutral)")
                    one = np.zeros(len(self.expressions))
                    for target, strength in ((row, s), (one, min(s, 1.0))):
                        wm, wf = strength_weights(strength, "moderate" in known, "extreme" in known)
                        for intensity, weight in (("moderate", wm), ("extreme", wf)):
                            if intensity in known:
                                target[self._index[f"{base}-{intensity}"]] += weight
                    own.append(one)
                rows[key] = (row, own)
            w[k] = rows[key][0]
            singles.append(rows[key][1])
        m = max([len(o) for o in singles] + [1])
        single = np.full((len(blends), m, len(self.expressions)), np.nan)
        for k, own in enumerate(singles):
            if own:
                single[k, :len(own)] = own
        return w, single

    def _targets(self, shapes: np.ndarray, e: np.ndarray, w: np.ndarray | tuple[np.ndarray, np.ndarray], mode: str,
                 clamp: bool) -> np.ndarray:
        """The computation behind :meth:`target_shape`: shapes (B, n, 2) showing cells ``e`` (B,) moved by the
        blend weights ``w`` (B, k) on the expression cells (or by ``(w, singles)`` as :meth:`_weights` gives them:
        the clamp's references)."""
        w, single = w if isinstance(w, tuple) else (w, None)
        params = similarity_params(shapes, self.reference, self._idx)
        x = apply_similarity(shapes, *params).reshape(len(shapes), -1)  # (B, 2n) model frame
        move = self._mover(x, e, mode)
        y = move(w, slice(None)).reshape(shapes.shape)
        xs = x.reshape(shapes.shape)
        if clamp:
            # The clamp's references: the source and each base expression of the blend on its own at min(s, 1).
            refs = None
            if single is not None:
                B, m = single.shape[:2]
                real = ~np.isnan(single[..., 0])  # (B, m): a base expression of the blend, not padding
                refs = np.repeat(xs[:, None], m, axis=1)  # padding: the source itself (the limits it gives anyway)
                if real.any():
                    rows = np.repeat(np.arange(B), m).reshape(B, m)[real]
                    refs[real] = move(single[real], rows).reshape((-1,) + shapes.shape[1:])
            y = self._clamp(y, xs, refs)
        # Align back onto the source (in the model frame) on the stable points, then to the image frame.
        y = align_batch(y, xs, self._idx)
        z, ca, cb = params
        return apply_similarity(y, 1.0 / z, cb, ca)

    def _mover(self, x: np.ndarray, e: np.ndarray, mode: str):
        """``move(w, rows)``: the model-frame shapes (len(w), 2n) of the people in rows ``rows`` of ``x`` (B, 2n),
        showing cells ``e[rows]``, moved by blend weights ``w`` (len(w), k)."""
        if mode == "transfer":
            dev = self.deviations
            f = (x - self.feature_mean) @ self.basis
            v = np.einsum("bij,bj->bi", self._gains[e], f - dev.neutral_mean - dev.means[e])

            def move(w, rows):
                ee, vv = e[rows], v[rows]
                # To the person's neutral shape, then each base expression's displacement.
                change = -dev.means[ee] - vv + w @ dev.means + (w * dev.beta[ee]).sum(axis=1)[:, None] * vv
                return x[rows] + change @ self.basis.T
            return move
        K, k = self._paper_estimator
        u = np.einsum("bpd,bd->bp", K[e], x) + k[e]
        G = self._maps

        def move(w, rows):
            uu = u[rows]
            y = (1.0 - w.sum(axis=1))[:, None] * (uu @ G[N0].T + self.offsets[N0])
            for t in np.flatnonzero(w.any(axis=0)):
                y += w[:, t, None] * (uu @ G[t].T + self.offsets[t])
            return y
        return move

    def _clamp(self, y: np.ndarray, source: np.ndarray, references: np.ndarray | None = None) -> np.ndarray:
        """Move only the PDM parameters beyond ``±3√λ_j`` back to the limit (the residual detail stays); batched
        over leading dimensions of ``y`` and ``source`` (..., n, 2).

        A face that is itself outside the training range (a turned head, an odd jaw) keeps its own parameters: the
        limit of each mode is widened to the source's ``|b_j|``, so strength 0 never distorts the input. And what
        the model predicts for this face from its data, each expression of the blend on its own at strength up to
        1 (``references`` (..., m, n, 2)), is never cut either: the limits are widened to those shapes' ``|b_j|``
        too, so the clamp bounds only extrapolation (strength above 1) and sums of expressions beyond what any one
        of them reaches. (A PDM's box judges identity and expression as one population: a face near the edge of
        the training identities lost 2-8 % of an expression's displacement to it, up to 8 % of the eye distance at
        a point, on helen-test; measured in the README.)
        """
        at_least = np.abs(self.pdm.tangent_params(source))
        if references is not None:
            b = self.pdm.tangent_params(references.reshape((-1,) + references.shape[-2:]))
            at_least = np.maximum(at_least, np.abs(b).reshape(references.shape[:-2] + b.shape[-1:]).max(axis=-2))
        return self.pdm.clamp_shape(y, limits=self.pdm.limits(at_least=at_least))

    # -- persistence -----------------------------------------------------------------------------------------------

    def save(self, path: str | Path) -> None:
        """Save as a versioned ``.npz`` model (kind ``expression``).

        Parameters
        ----------
        path : str or Path
            File to write (atomically).
        """
        meta = {"scheme": self.scheme.name, "scheme_definition": self.scheme.to_dict(), "people": list(self.people),
                "n_points": self.n_points, "noise": self.noise, "regularisation": dict(self.regularisation),
                "info": dict(self.info), "expressions": list(self.expressions)}
        d = self.deviations
        arrays = {"imputed": self.imputed, "reference": self.reference, "feature_mean": self.feature_mean,
                  "offsets": self.offsets, "basis": self.basis, "core": self.core,
                  "person_factor": self.person_factor, "expression_factor": self.expression_factor,
                  "feature_factor": self.feature_factor, "prior_mean": self.prior_mean, "prior_cov": self.prior_cov,
                  "align_indices": self.align_indices, "dev_neutral_mean": d.neutral_mean, "dev_means": d.means,
                  "dev_identity_factor": d.identity_factor, "dev_deviation_factors": d.deviation_factors,
                  "dev_beta": d.beta, **self.pdm.to_arrays("pdm_")}
        if self.skin is not None:  # an optional block: a model without it is written as before
            record, skin_arrays = self.skin.to_record()
            meta["skin_ratio"] = record
            arrays.update(skin_arrays)
        save_model(path, KIND, meta, arrays)

    @classmethod
    def load(cls, path: str | Path, scheme: str | None = None) -> "ExpressionModel":
        """Load a model saved by :meth:`save`; foreign, corrupt or inconsistent files raise :class:`ModelError`.

        Parameters
        ----------
        path : str or Path
            A file written by :meth:`save`.
        scheme : str, optional
            Scheme name the model must be for; None accepts any.

        Returns
        -------
        ExpressionModel
            The model.

        Raises
        ------
        ModelError
            Missing, foreign, corrupt, tampered or inconsistent file, or the wrong scheme.
        """
        return cls(*read_expression_model(path, scheme))


def default_model_path() -> Path:
    """Path of the bundled default model (``resources/models/expressions-face78.npz``)."""
    return resources.path("models", "expressions-face78.npz")


@cache
def load_default_expression_model() -> ExpressionModel:
    """The bundled default face78 expression model (loaded once)."""
    path = default_model_path()
    if not path.exists():
        raise ModelError(f"{path}: the bundled expression model is missing; build it with `mien train-expressions`")
    return ExpressionModel.load(path, scheme="face78")
