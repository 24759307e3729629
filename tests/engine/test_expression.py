"""Expression model on synthetic person × expression data from a known multilinear model (face22), plus I/O."""

import zipfile

import numpy as np
import pytest

from engine.constants import EXPRESSIONS, N_EXPRESSIONS
from engine.errors import MienError, ModelError, ShapeError
from engine.expressions.expression import ExpressionModel, default_model_path, load_default_expression_model
from engine.files.model_io import load_model, save_model
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import read_landmarks
from engine.shapes.procrustes import SimilarityTransform, align_batch

SCHEME = load_scheme("face22")
STABLE = list(SCHEME.stable)
EINSTEIN = read_landmarks(default_model_path().parents[1] / "samples" / "einstein.pts")
BASE = SCHEME.derive_from(EINSTEIN, "ibug68")[0]
FACE = np.linalg.norm(BASE[SCHEME.normalisation[0]] - BASE[SCHEME.normalisation[1]])


class Truth:
    """A known model: x_{i,e} = base + D_e + Σ_p u_ip T_pe + noise, each shape then moved by a random similarity."""

    def __init__(self, rng, rank=3, noise=0.002):
        self.rng = rng
        self.D = rng.normal(scale=0.08 * FACE, size=(N_EXPRESSIONS, 22, 2))
        self.D[0] = 0
        self.T = rng.normal(scale=0.03 * FACE, size=(rank, N_EXPRESSIONS, 22, 2))
        self.T[:, :, STABLE] *= 0.1  # the stable points barely move
        self.noise = noise

    def people(self, m, *, clean_too=False):
        u = self.rng.normal(size=(m, self.T.shape[0]))
        clean = BASE + self.D[None] + np.einsum("ip,pend->iend", u, self.T)
        noisy = clean + self.rng.normal(scale=self.noise * FACE, size=clean.shape)
        return (noisy, clean) if clean_too else noisy

    def posed(self, *many):
        """Each shape moved by a random similarity (the same one for the same cell of every array given)."""
        outs = [np.empty_like(a) for a in many]
        for idx in np.ndindex(many[0].shape[:2]):
            t = SimilarityTransform(self.rng.uniform(0.5, 2), self.rng.uniform(-0.3, 0.3), tuple(self.rng.uniform(-50, 50, 2)))
            for a, out in zip(many, outs):
                out[idx] = t(a[idx])
        return outs[0] if len(outs) == 1 else outs


def stable_error(pred, truth):
    """Mean point error after aligning pred onto truth on the stable points, in units of the eye-corner distance."""
    return float(np.linalg.norm(align_batch(pred, truth, STABLE) - truth, axis=-1).mean() / FACE)


@pytest.fixture(scope="module")
def truth():
    return Truth(np.random.default_rng(7))


@pytest.fixture(scope="module")
def complete(truth):
    shapes = truth.people(40)
    return ExpressionModel.from_tensor(truth.posed(shapes), np.ones((40, N_EXPRESSIONS), bool), SCHEME), shapes


def test_recovers_held_out_people_from_one_shape(truth, complete):
    model, _ = complete
    new = truth.people(10)
    posed = truth.posed(new)
    for source in (0, 6):  # from neutral and from happy-extreme? (index 6 = sad-extreme) any expression works
        err = {"none": [], "paper": [], "transfer": []}
        for i in range(len(new)):
            for mode in ("paper", "transfer"):
                rebuilt = model.rebuild(posed[i, source], EXPRESSIONS[source], mode)
                err[mode] += [stable_error(rebuilt[t], posed[i, t]) for t in range(N_EXPRESSIONS) if t != source]
            err["none"] += [stable_error(posed[i, source], posed[i, t]) for t in range(N_EXPRESSIONS) if t != source]
        means = {k: np.mean(v) for k, v in err.items()}
        assert means["paper"] < 0.35 * means["none"], means
        assert means["transfer"] < 0.6 * means["none"], means


def test_rebuild_returns_the_source_shape_for_its_own_expression_in_transfer_mode(truth, complete):
    model, _ = complete
    shape = truth.posed(truth.people(1))[0, 3]
    np.testing.assert_allclose(model.rebuild(shape, EXPRESSIONS[3], "transfer")[3], shape, atol=1e-8)


def test_imputation_beats_mean_fill_and_reports_imputed_cells(truth):
    rng = np.random.default_rng(3)
    shapes = truth.people(30)
    observed = rng.random((30, N_EXPRESSIONS)) > 0.45
    observed[:, 0] = True
    observed[:3] = True  # every expression shown by someone
    model = ExpressionModel.from_tensor(truth.posed(shapes), observed, SCHEME, regularisation=10.0)
    np.testing.assert_array_equal(model.imputed, ~observed)
    cells = model.cell_shapes()
    # Truth in the model frame, and the starting guess (person mean + expression mean offset) computed from it.
    X = np.stack([[model.to_model_frame(s) for s in row] for row in shapes])
    expr_mean = np.stack([X[observed[:, e], e].mean(axis=0) for e in range(N_EXPRESSIONS)])
    offset = np.stack([(X[i, observed[i]] - expr_mean[observed[i]]).mean(axis=0) for i in range(30)])
    mean_fill = expr_mean[None] + offset[:, None]
    missing = ~observed
    err_model = np.linalg.norm(cells[missing] - X[missing], axis=-1).mean()
    err_mean = np.linalg.norm(mean_fill[missing] - X[missing], axis=-1).mean()
    assert err_model < 0.6 * err_mean, (err_model, err_mean)


def test_regularisation_beats_plain_least_squares_with_few_people():
    truth = Truth(np.random.default_rng(11), rank=6, noise=0.02)
    train = truth.posed(truth.people(8))
    test, clean = truth.posed(*truth.people(12, clean_too=True))  # noisy inputs, judged against clean targets
    obs = np.ones((8, N_EXPRESSIONS), bool)
    reg = ExpressionModel.from_tensor(train, obs, SCHEME, person_rank=8)  # λ cross-validated
    plain = ExpressionModel.from_tensor(train, obs, SCHEME, person_rank=8, regularisation=1e-8)

    def paper_error(model):
        return np.mean([stable_error(model.rebuild(test[i, s], EXPRESSIONS[s], "paper")[t], clean[i, t])
                        for i in range(len(test)) for s in (0, 5, 12) for t in range(N_EXPRESSIONS) if t != s])

    assert reg.regularisation["paper"] > 1e-8
    assert paper_error(reg) < 0.95 * paper_error(plain), (paper_error(reg), paper_error(plain))


def test_strengths_and_blends_follow_the_rebuilt_shapes(truth, complete):
    model, _ = complete
    shape = truth.posed(truth.people(1))[0, 0]
    rebuilt = model.rebuild(shape, "neutral", "transfer")
    idx = {e: k for k, e in enumerate(EXPRESSIONS)}
    # s = 0 from neutral, or an empty blend: the face is unchanged.
    np.testing.assert_allclose(model.target_shape(shape, "neutral", {"happy": 0.0}, clamp=False), shape, atol=1e-8)
    np.testing.assert_allclose(model.target_shape(shape, "neutral", {}, clamp=False), shape, atol=1e-8)
    # From another expression, an empty blend is the person's neutral face as rebuilt.
    other = truth.posed(truth.people(1))[0, 8]
    np.testing.assert_allclose(model.target_shape(other, EXPRESSIONS[8], {}, clamp=False),
                               align_batch(model.rebuild(other, EXPRESSIONS[8], "transfer")[0], other, STABLE), atol=1e-8)
    # s = 1 and s = 0.5: the extreme and moderate shapes (up to the final stable-point alignment).
    for s, e in ((1.0, "happy-extreme"), (0.5, "happy-moderate")):
        got = model.target_shape(shape, "neutral", {"happy": s}, clamp=False)
        np.testing.assert_allclose(got, align_batch(rebuilt[idx[e]], shape, STABLE), atol=1e-8)
    # A blend adds the displacements from neutral.
    blend = model.target_shape(shape, "neutral", {"happy": 1.0, "surprise": 0.5}, clamp=False)
    summed = rebuilt[idx["happy-extreme"]] + rebuilt[idx["surprise-moderate"]] - rebuilt[0]
    np.testing.assert_allclose(blend, align_batch(summed, shape, STABLE), atol=1e-8)
    # Exaggeration s = 1.5 leaves the PDM's ±3√λ box, widened to the source's own |b| and to each expression of
    # the blend on its own at strength 1 (what the model's data show for this face); the clamp puts back exactly
    # the parameters beyond that, measured as Cootes defines b: tangent space of the aligned shape.
    mean = model.pdm.mean.reshape(-1)

    def params(y):
        a = align_batch(y, model.pdm.mean).reshape(-1)
        return model.pdm.components.T @ (a / (a @ mean) - mean)

    blend = {"happy": 1.5, "surprise": 1.5, "angry": 1.5}
    singles = [params(model.target_shape(shape, "neutral", {b: 1.0}, clamp=False)) for b in blend]
    limit = np.maximum(3 * np.sqrt(model.pdm.eigenvalues), np.abs(np.vstack([params(shape)] + singles)).max(axis=0))
    wild = params(model.target_shape(shape, "neutral", blend, clamp=False))
    assert (np.abs(wild) > 1.5 * limit).any()  # the premise: the exaggeration does leave the box
    np.testing.assert_allclose(params(model.target_shape(shape, "neutral", blend)), np.clip(wild, -limit, limit),
                               atol=1e-9)
    # Each expression at strength up to 1, alone, is what the data show: the clamp leaves it as it is.
    for b in blend:
        for s in (0.5, 1.0):
            np.testing.assert_allclose(model.target_shape(shape, "neutral", {b: s}),
                                       model.target_shape(shape, "neutral", {b: s}, clamp=False), atol=1e-12)


def test_target_shape_is_in_the_image_frame_of_its_input(truth, complete):
    model, _ = complete
    shape = truth.people(1)[0, 0]
    t = SimilarityTransform(2.5, 0.4, (300.0, -20.0))
    np.testing.assert_allclose(model.target_shape(t(shape), "neutral", {"sad": 0.8}),
                               t(model.target_shape(shape, "neutral", {"sad": 0.8})), atol=1e-7)


def test_save_load_round_trip(tmp_path, truth, complete):
    model, _ = complete
    path = tmp_path / "m.npz"
    model.save(path)
    back = ExpressionModel.load(path, scheme="face22")
    shape = truth.posed(truth.people(1))[0, 4]
    for mode in ("paper", "transfer"):
        np.testing.assert_allclose(back.target_shape(shape, EXPRESSIONS[4], {"fear": 0.7}, mode=mode),
                                   model.target_shape(shape, EXPRESSIONS[4], {"fear": 0.7}, mode=mode), atol=1e-12)
    assert back.regularisation == model.regularisation and back.people == model.people
    np.testing.assert_array_equal(back.imputed, model.imputed)


def _rewrite(path, out, meta_update=None, array_update=None):
    meta, arrays = load_model(path, "expression")
    meta = {k: v for k, v in meta.items() if k not in ("format", "format_version", "kind")} | (meta_update or {})
    arrays.update(array_update or {})
    save_model(out, "expression", meta, arrays)


def test_foreign_corrupt_and_tampered_files_refused(tmp_path, complete):
    model, _ = complete
    path = tmp_path / "m.npz"
    model.save(path)
    with pytest.raises(ModelError, match="scheme"):
        ExpressionModel.load(path, scheme="face78")
    model.pdm.save(tmp_path / "pdm.npz")
    with pytest.raises(ModelError, match="expected a 'expression'"):
        ExpressionModel.load(tmp_path / "pdm.npz")
    # Wrong format version: rewrite the metadata record by hand.
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    meta = members["__meta__.npy"]
    with zipfile.ZipFile(tmp_path / "v.npz", "w") as z:
        for n, data in members.items():
            z.writestr(n, data.replace(b'"format_version": 1', b'"format_version": 9') if n == "__meta__.npy" else data)
    assert b'"format_version": 1' in meta
    with pytest.raises(ModelError, match="version"):
        ExpressionModel.load(tmp_path / "v.npz")
    bad = tmp_path / "bad.npz"
    for update in ({"person_factor": model.person_factor * 2}, {"offsets": np.full_like(model.offsets, np.nan)},
                   {"prior_cov": -np.eye(len(model.prior_cov))}, {"basis": model.basis[:, :-1]},
                   {"imputed": model.imputed[:, :5]}):
        _rewrite(path, bad, array_update=update)
        with pytest.raises(ModelError):
            ExpressionModel.load(bad)
    _rewrite(path, bad, meta_update={"regularisation": {"paper": -1}})
    with pytest.raises(ModelError):
        ExpressionModel.load(bad)
    (tmp_path / "trunc.npz").write_bytes(path.read_bytes()[:500])
    with pytest.raises(ModelError):
        ExpressionModel.load(tmp_path / "trunc.npz")


def test_bad_inputs_raise_clear_errors(truth, complete):
    model, _ = complete
    shape = truth.people(1)[0, 0]
    with pytest.raises(MienError, match="unknown expression 'grin'"):
        model.target_shape(shape, "grin", {"happy": 1.0})
    with pytest.raises(MienError, match="unknown base expression 'happy-extreme'"):
        model.target_shape(shape, "neutral", {"happy-extreme": 1.0})
    with pytest.raises(MienError, match="outside"):
        model.target_shape(shape, "neutral", {"happy": 1.6})
    with pytest.raises(MienError, match="mode"):
        model.target_shape(shape, "neutral", {"happy": 1.0}, mode="magic")
    with pytest.raises(MienError, match="targets"):
        model.target_shape(shape, "neutral", [("happy", 1.0)])
    nan = shape.copy()
    nan[3] = np.nan
    with pytest.raises(ShapeError, match="NaN"):
        model.target_shape(nan, "neutral", {"happy": 1.0})
    with pytest.raises(ShapeError, match="21 points"):
        model.rebuild(shape[:21], "neutral")
    for not_a_shape in ("abc", [[1.0, 2.0], [3.0]], np.zeros((2, 22, 2))):
        with pytest.raises(ShapeError):
            model.target_shape(not_a_shape, "neutral", {"happy": 1.0})
    with pytest.raises(ShapeError, match="coincide"):
        model.target_shape(np.ones((22, 2)), "neutral", {"happy": 1.0})
    with pytest.raises(MienError, match="unknown expression-model option"):
        ExpressionModel.from_tensor(truth.people(3), np.ones((3, 13), bool), SCHEME, rank=3)
    for bad in ({"regularisation": float("inf")}, {"regularisation": 0.0}, {"regularisation": "a"},
                {"person_rank": "a"}, {"person_rank": 0}):
        with pytest.raises(MienError, match="rank|regularisation"):
            ExpressionModel.from_tensor(truth.people(3), np.ones((3, 13), bool), SCHEME, **bad)


def test_default_model_is_bundled_and_cached():
    model = load_default_expression_model()
    assert model is load_default_expression_model()
    assert model.scheme.name == "face78" and model.n_points == 78 and model.imputed.shape == (len(model.people), 13)
    assert default_model_path().stat().st_size < 5_000_000
    out = model.target_shape(EINSTEIN, "neutral", {"happy": 0.8})  # 68 points: face78 derives the rest
    assert out.shape == (78, 2) and np.isfinite(out).all()


def test_tiny_datasets_train_and_synthesise(truth):
    # Two complete people: too few to cross-validate, the defaults are used and recorded.
    two = ExpressionModel.from_tensor(truth.posed(truth.people(2)), np.ones((2, N_EXPRESSIONS), bool), SCHEME)
    assert "note" in two.info["cross_validation"]
    # Three people, one of them showing neutral only.
    shapes = truth.posed(truth.people(3))
    observed = np.ones((3, N_EXPRESSIONS), bool)
    observed[2, 1:] = False
    three = ExpressionModel.from_tensor(np.where(observed[..., None, None], shapes, np.nan), observed, SCHEME)
    assert three.imputed.sum() == 12
    for model in (two, three):
        for mode in ("paper", "transfer"):
            out = model.target_shape(shapes[0, 0], "neutral", {"happy": 1.0, "sad": 0.4}, mode=mode)
            assert out.shape == (22, 2) and np.isfinite(out).all()


def test_strength_zero_leaves_an_out_of_range_face_unchanged():
    """The PDM clamp never distorts the input: Einstein's turned head lies outside CK+'s ±3σ box."""
    from engine.expressions.expression import load_default_expression_model
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape

    import resources

    model = load_default_expression_model()
    x, _ = load_shape(resources.path("samples", "einstein.pts"), load_scheme(model.scheme))
    b = model.pdm.fit(x, sigmas=np.inf).b
    assert (np.abs(b) > 3 * np.sqrt(model.pdm.eigenvalues)).any()  # the premise: outside the box
    np.testing.assert_allclose(model.target_shape(x, "neutral", {}), x, atol=1e-6)
    eye = np.linalg.norm(x[36] - x[45])
    moved = np.linalg.norm(model.target_shape(x, "neutral", {"happy": 1.0}) - x, axis=1)
    assert moved[48:68].mean() > 0.03 * eye


def test_person_vectors_of_one_person_agree_across_expressions(truth, complete):
    """The MAP person vector (HOSVD person mode) depends on who it is more than on the expression it is read from:
    each vector lies nearest the mean of its own person's *other* vectors, not another person's."""
    model, _ = complete
    posed = truth.posed(truth.people(6))
    sources = (0, 4, 9, 12)
    u = np.stack([[model.person_vector(posed[i, s], EXPRESSIONS[s]) for s in sources] for i in range(6)])
    for i in range(6):
        for k in range(len(sources)):
            own = np.delete(u[i], k, axis=0).mean(axis=0)
            others = np.delete(u, i, axis=0).mean(axis=1)
            assert np.linalg.norm(u[i, k] - own) < np.linalg.norm(u[i, k] - others, axis=1).min(), (i, k)
