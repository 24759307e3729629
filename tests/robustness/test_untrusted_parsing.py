"""Nothing is ever unpickled; fuzzed scheme JSON, image bytes and model bytes give a result or the module's own
error."""

from __future__ import annotations

import ast
import io
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import resources
from engine.errors import ImageError, ModelError, SchemeError
from engine.files.imageio import read_image
from engine.files.model_io import load_model, save_model
from engine.shapes.scheme import LandmarkScheme

ROOT = Path(__file__).resolve().parents[2]
SOURCES = [p for d in ("engine", "gui", "resources") for p in (ROOT / d).rglob("*.py")]


_UNPICKLERS = {f"{mod}.{fn}" for mod in ("pickle", "cPickle", "dill", "joblib", "torch") for fn in ("load", "loads")}


def unpickling_calls(path: Path) -> list[str]:
    """``np.load`` calls whose ``allow_pickle`` is not literally False and pickle-like loads, in one walk of the
    file."""
    text = path.read_text(encoding="utf-8")
    found = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ImportFrom) and node.module:  # from pickle import loads
            found += [f"{path}:{node.lineno} {node.module}.{a.name}" for a in node.names
                      if f"{node.module}.{a.name}" in _UNPICKLERS]
        if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
            continue
        base = node.func.value.id if isinstance(node.func.value, ast.Name) else ""
        dotted = f"{base}.{node.func.attr}"
        if dotted in ("np.load", "numpy.load"):
            found += [f"{path}:{node.lineno} np.load(allow_pickle={ast.unparse(kw.value)})" for kw in node.keywords
                      if kw.arg == "allow_pickle" and not (isinstance(kw.value, ast.Constant) and kw.value.value is False)]
        elif dotted in _UNPICKLERS:
            found.append(f"{path}:{node.lineno} {dotted}")
    if re.search(r"allow_pickle\s*=\s*True", text):
        found.append(f"{path}: allow_pickle=True")
    return found


def test_sources_never_unpickle(tmp_path):
    """No np.load with allow_pickle=True, no pickle/joblib/dill load anywhere in the shipped code."""
    assert len(SOURCES) > 20
    assert [o for path in SOURCES for o in unpickling_calls(path)] == []
    # The check itself finds each kind of offence (it would pass vacuously if it matched nothing).
    bad = tmp_path / "bad.py"
    bad.write_text("import pickle, numpy as np\nfrom dill import load\nnp.load(f, allow_pickle=flag)\npickle.loads(b)\n"
                   "x = dict(allow_pickle=True)\n")
    assert len(unpickling_calls(bad)) == 4


def test_loading_models_never_asks_numpy_for_pickles(monkeypatch, tmp_path):
    """At run time too: every np.load while loading the bundled models (and a pickle) passes allow_pickle=False."""
    import pickle

    from engine.fitting.asm import ActiveShapeModel
    from engine.expressions.expression import ExpressionModel

    calls = []
    real = np.load

    def spy(*args, **kwargs):
        calls.append(kwargs.get("allow_pickle", "default"))
        return real(*args, **kwargs)

    monkeypatch.setattr(np, "load", spy)
    ExpressionModel.load(resources.path("models", "expressions-face78.npz"))
    ActiveShapeModel.load(resources.path("models", "asm-face78.npz"))
    evil = tmp_path / "evil.npz"
    buf = io.BytesIO()
    np.savez(buf, __meta__=np.frombuffer(b'{"format": "mien-model"}', np.uint8), x=np.array([object()], dtype=object))
    evil.write_bytes(buf.getvalue())
    with pytest.raises(ModelError, match="pickle"):
        load_model(evil, "pdm")
    (tmp_path / "p.npz").write_bytes(pickle.dumps([1, 2]))
    with pytest.raises(ModelError, match="pickle"):
        load_model(tmp_path / "p.npz", "pdm")
    assert calls and all(c is False for c in calls), calls


def test_model_declaring_too_much_data_is_refused_before_decompressing(tmp_path):
    path = tmp_path / "big.npz"
    save_model(path, "pdm", {}, {"zeros": np.zeros((500, 500))})  # 2 MB of zeros compress to a few kB
    assert path.stat().st_size < 20_000
    assert load_model(path, "pdm")[1]["zeros"].shape == (500, 500)
    with pytest.raises(ModelError, match="over the limit"):
        load_model(path, "pdm", max_bytes=1_000_000)


# ------------------------------------------------------------------------------------------------ fuzzing

FACE22 = json.loads((ROOT / "resources" / "schemes" / "face22.json").read_text())
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 100) | st.floats(allow_nan=True) | st.text(max_size=6),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=3), max_leaves=12)


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_scheme_from_dict_gives_a_scheme_or_scheme_error(data):
    scheme = json.loads(json.dumps(FACE22))
    keys = list(scheme)
    for _ in range(data.draw(st.integers(1, 3))):
        key = data.draw(st.sampled_from(keys + ["extra"]))
        action = data.draw(st.sampled_from(["replace", "delete", "mutate"]))
        if action == "delete":
            scheme.pop(key, None)
        elif action == "replace" or not isinstance(scheme.get(key), (list, dict)) or not scheme.get(key):
            scheme[key] = data.draw(JSON_VALUES)
        elif isinstance(scheme[key], list):
            i = data.draw(st.integers(0, len(scheme[key]) - 1))
            scheme[key][i] = data.draw(JSON_VALUES)
        else:
            sub = data.draw(st.sampled_from(sorted(scheme[key])))
            scheme[key][sub] = data.draw(JSON_VALUES)
    try:
        result = LandmarkScheme.from_dict(scheme)
    except SchemeError:
        return
    assert result.n_points >= 3 and len(set(result.names)) == result.n_points
    assert all(0 <= i < result.n_points for c in result.contours for i in c.indices)


def _encoded(ext: str) -> bytes:
    img = np.random.default_rng(5).integers(0, 255, (24, 32, 3), np.uint8)
    return cv2.imencode(ext, img)[1].tobytes()


IMAGES = {ext: _encoded(ext) for ext in (".png", ".jpg", ".tiff", ".bmp", ".webp")}


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(sorted(IMAGES)), st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=6),
       st.one_of(st.none(), st.integers(0, 4000)))
def test_mutated_image_bytes_give_an_image_or_image_error(tmp_path, ext, flips, cut):
    data = bytearray(IMAGES[ext])
    for pos, value in flips:
        data[pos % len(data)] = value
    if cut is not None:
        data = data[:cut]
    path = tmp_path / f"fuzz{ext}"
    path.write_bytes(bytes(data))
    try:
        image = read_image(path, max_pixels=10**6)  # a small limit: a flipped header must not allocate gigabytes
    except ImageError as exc:
        assert str(path) in str(exc)
        return
    assert image.ndim in (2, 3) and image.size > 0 and image.shape[0] * image.shape[1] <= 10**6


@pytest.fixture(scope="module")
def small_model(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("m") / "m.npz"
    save_model(path, "pdm", {"scheme": "face78"}, {"mean": np.arange(20.0).reshape(10, 2), "k": np.arange(4)})
    return path.read_bytes()


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=6),
       st.one_of(st.none(), st.integers(0, 2000)))
def test_mutated_model_bytes_give_a_model_or_model_error(tmp_path, small_model, flips, cut):
    data = bytearray(small_model)
    for pos, value in flips:
        data[pos % len(data)] = value
    if cut is not None:
        data = data[:cut]
    path = tmp_path / "fuzz.npz"
    path.write_bytes(bytes(data))
    try:
        meta, arrays = load_model(path, "pdm")
    except ModelError as exc:
        assert str(path) in str(exc)
        return
    assert meta["kind"] == "pdm" and all(isinstance(a, np.ndarray) and a.dtype != object for a in arrays.values())


NAMES = st.sampled_from(["neutral", "happy-extreme", "sad-moderate", "grumpy", "Happy", "neutral.copy", ".hidden", ""])
EXTS = st.sampled_from([".pts", ".ljson", ".csv", ".jpg", ".txt", ""])
CONTENT = st.one_of(st.sampled_from(["version: 1\nn_points: 3\n{\n1 2\n3 4\n5 6\n}\n", "x,y\n1,2\n", "{}", "",
                                     "version: 1\nn_points: 68\n{\n" + "1 1\n" * 68 + "}\n"]),
                    st.text(max_size=60))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from(["p0", "p1", "P 2", "..", "é"]), NAMES, EXTS, CONTENT), max_size=8))
def test_dataset_scan_and_load_give_data_or_mien_error(tmp_path_factory, files):
    """Random person folders of random files: Dataset.open, check_trainable and shape_tensor never crash."""
    from engine.shapes.dataset import Dataset
    from engine.errors import MienError

    root = tmp_path_factory.mktemp("ds")
    for person, name, ext, content in files:
        folder = root / person
        folder.mkdir(exist_ok=True)
        if name + ext:
            (folder / f"{name}{ext}").write_text(content, encoding="utf-8")
    try:
        ds = Dataset.open(root)
        tensor, observed, people = ds.shape_tensor()
        ds.check_trainable()
    except MienError:
        return
    assert tensor.shape[:2] == observed.shape and np.isfinite(tensor[observed]).all()


@settings(max_examples=200, deadline=None)
@given(st.one_of(
    st.lists(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=3), max_size=6),
    st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), min_size=0, max_size=6),
    st.sampled_from(["abc", None, 3.0, [[1, "x"]], [[[1, 2]]], np.zeros((0, 2)), np.zeros((2, 2)), [[1, 2], [3, 5]]])))
def test_shape_validation_gives_a_shape_or_shape_error(value):
    from engine.errors import ShapeError
    from engine.shapes.validation import check_nondegenerate, check_shape

    try:
        shape = check_nondegenerate(check_shape(value))
    except ShapeError:
        return
    assert shape.dtype == np.float64 and shape.ndim == 2 and shape.shape[1] == 2 and np.isfinite(shape).all()


@pytest.fixture(scope="module")
def bundled_contents():
    from tests.robustness.bad_files import read_npz

    return {kind: read_npz(resources.path("models", name))
            for kind, name in (("expression", "expressions-face78.npz"), ("asm", "asm-face78.npz"))}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(["expression", "expression", "expression", "asm"]), st.data())
def test_edited_model_metadata_gives_a_model_or_model_error(tmp_path, bundled_contents, kind, data):
    """Any metadata value replaced by any JSON value: the loader answers with a model or a ModelError."""
    from tests.robustness.bad_files import write_npz
    from engine.fitting.asm import ActiveShapeModel
    from engine.expressions.expression import ExpressionModel

    meta, arrays = bundled_contents[kind]
    meta = json.loads(json.dumps(meta))
    for key in data.draw(st.lists(st.sampled_from(sorted(meta)), min_size=1, max_size=3, unique=True)):
        meta[key] = data.draw(JSON_VALUES)
    path = write_npz(tmp_path / "edited.npz", meta, arrays)
    try:
        model = (ExpressionModel if kind == "expression" else ActiveShapeModel).load(path)
    except ModelError as exc:
        assert str(path) in str(exc)
        return
    assert model.pdm.n_points == 78
