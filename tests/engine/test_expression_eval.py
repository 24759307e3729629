"""Expression evaluation: the NME measure by hand, mean deltas by hand, and the required margins on real CK+ data."""

import json
import shutil

import numpy as np
import pytest

from engine.cli import main
from engine.constants import EXPRESSIONS, N_EXPRESSIONS
from engine.shapes.dataset import Dataset
from engine.errors import MienError
from engine.expressions.expression_eval import METHODS, _mean_deltas, evaluate, nme, person_folds, target_of
from engine.shapes.procrustes import SimilarityTransform

#: A 6-point "face": eye corners 0 and 1 (10 apart) and 2, 3 stable; 4, 5 free.
TRUTH = np.array([[0.0, 0.0], [10.0, 0.0], [3.0, 0.0], [7.0, 0.0], [5.0, 5.0], [5.0, 8.0]])
STABLE = [0, 1, 2, 3]


def test_nme_ignores_similarity_and_measures_free_points_by_hand():
    moved = SimilarityTransform(2.0, 0.7, (30.0, -4.0))(TRUTH)
    assert nme(moved, TRUTH, STABLE, np.ones(6, bool), (0, 1)) == pytest.approx(0.0, abs=1e-12)
    # Point 5 off by (3, 4): error 5 on one of 6 points, mean 5/6, eye distance 10 → NME 1/12, whatever the pose.
    wrong = TRUTH.copy()
    wrong[5] += [3.0, 4.0]
    pred = SimilarityTransform(0.5, -1.0, (7.0, 7.0))(wrong)
    assert nme(pred, TRUTH, STABLE, np.ones(6, bool), (0, 1)) == pytest.approx(1 / 12)
    # Measured on points 4 and 5 only: mean error 5/2 → NME 1/4.
    measured = np.array([False, False, False, False, True, True])
    assert nme(pred, TRUTH, STABLE, measured, (0, 1)) == pytest.approx(0.25)


def test_mean_deltas_by_hand():
    # Three people, one-number "shapes": x[i, e] = 10 i + e for the cells observed.
    observed = np.zeros((3, N_EXPRESSIONS), bool)
    observed[:, 0] = True
    observed[0, [1, 2]] = True
    observed[1, 1] = True
    observed[2, 3] = True
    x = (10.0 * np.arange(3)[:, None] + np.arange(N_EXPRESSIONS)[None])[..., None]
    d = _mean_deltas(x, observed)
    assert d[0, 1, 0] == pytest.approx(1.0)  # people 0 and 1: (1 − 0) and (11 − 10)
    assert d[1, 2, 0] == pytest.approx(1.0)  # person 0 only: 2 − 1
    assert d[2, 3, 0] == pytest.approx(1.0)  # nobody has both 2 and 3: via neutral, (0 − 2) + (23 − 20) = 1
    assert d[3, 0, 0] == pytest.approx(-3.0)


def test_target_of_maps_expression_ids_to_strengths():
    assert target_of("neutral") == {}  # the empty blend: the person's neutral face
    assert target_of("sad-moderate") == {"sad": 0.5}
    assert target_of("surprise-extreme") == {"surprise": 1.0}


def _check_margins(result):
    n, a = result["from_neutral"], result["from_any"]
    assert set(n) == set(a) == set(METHODS)
    assert n["transfer"] <= n["mean_delta"], n  # transfer no worse than the mean-delta baseline from neutral
    assert a["transfer"] <= 0.92 * a["mean_delta"], a  # and clearly better from any expression
    assert n["paper"] < n["none"] and a["paper"] < a["none"], (n, a)  # regularised rebuild beats no change


def test_person_folds_by_hand():
    np.testing.assert_array_equal(person_folds(7, 3), [0, 1, 2, 0, 1, 2, 0])
    np.testing.assert_array_equal(person_folds(4, None), [0, 1, 2, 3])  # leave-one-person-out
    np.testing.assert_array_equal(person_folds(4, 10), [0, 1, 2, 3])  # more folds than people: one person each
    for bad in (1, 0, -2, 2.5, True):
        with pytest.raises(MienError):
            person_folds(5, bad)


def test_required_margins_cross_validated_by_person_on_ckplus(ckplus):
    result = evaluate(Dataset.open(ckplus))  # 10 folds by person, the default
    assert result["folds"] == 10
    # The baselines reproduce the reference figures (none 4.7 % / 5.6 %, mean-delta 3.3 % / 3.75 %).
    assert result["from_neutral"]["none"] == pytest.approx(0.047, abs=0.001)
    assert result["from_any"]["none"] == pytest.approx(0.056, abs=0.001)
    assert result["from_neutral"]["mean_delta"] == pytest.approx(0.033, abs=0.001)
    assert result["n_pairs"] == {"from_neutral": 368, "from_any": 3096}
    _check_margins(result)
    assert set(result["per_expression"]) >= {"neutral", "happy-extreme"}


def test_required_margins_on_unseen_people_train_test_cli(ckplus, tmp_path, capsys):
    people = sorted(p.name for p in ckplus.iterdir() if p.is_dir())
    for k, person in enumerate(people):  # 21 test people, 31 training people; .pts copied to tmp only
        dst = tmp_path / ("test" if k % 5 in (1, 3) else "train") / person
        dst.mkdir(parents=True)
        for f in (ckplus / person).glob("*.pts"):
            shutil.copy(f, dst / f.name)
    assert main(["eval-expressions", str(tmp_path / "train"), "--test", str(tmp_path / "test"), "--json"]) == 0
    out = capsys.readouterr()
    result = json.loads(out.out)
    assert "eval-expressions [" in out.err  # progress on stderr even under --json
    assert set(result) >= {"from_neutral", "from_any", "per_expression"}
    _check_margins(result)
    # And the other way round: fewer training people (21) than test people (31).
    _check_margins(evaluate(Dataset.open(tmp_path / "test"), Dataset.open(tmp_path / "train")))


def test_leave_one_person_out_and_folds_from_the_cli_on_a_small_set(tmp_path, capsys):
    """Six synthetic people in a dataset folder: --folds loo trains six models, --folds 3 three; both measure every
    pair of every person once."""
    from engine.benchmarks.expressions import synthetic_people
    from engine.shapes.shapes_io import write_landmarks

    tensor, observed = synthetic_people(6, seed=3, complete_every=2)  # people 0, 2, 4 show every expression
    for i in range(6):
        for e in np.flatnonzero(observed[i]):
            write_landmarks(tmp_path / f"p{i}" / f"{EXPRESSIONS[e]}.pts", tensor[i, e])
    n_pairs = int(sum(k * (k - 1) for k in observed.sum(axis=1)))
    for folds, expect in (("loo", 6), ("3", 3)):
        assert main(["eval-expressions", str(tmp_path), "--folds", folds, "--json"]) == 0
        out = capsys.readouterr()
        result = json.loads(out.out)
        assert result["folds"] == expect and result["n_pairs"]["from_any"] == n_pairs
        assert f"{expect}/{expect}" in out.err
    with pytest.raises(SystemExit):
        main(["eval-expressions", str(tmp_path), "--folds", "1"])
    assert "at least 2 folds" in capsys.readouterr().err


def test_batched_target_shapes_are_the_single_computation(ckplus):
    """The evaluation's batched predictions are exactly what synthesis computes one shape at a time."""
    from engine.expressions.expression import load_default_expression_model
    from engine.shapes.shapes_io import load_shape

    model = load_default_expression_model()
    rows = [("S010", "neutral", {"happy": 1.0}), ("S011", "surprise-extreme", {"sad": 0.5, "angry": 0.3}),
            ("S011", "happy-moderate", {}), ("S014", "neutral", {"fear": 1.4})]
    shapes = np.stack([load_shape(ckplus / p / f"{e}.pts", model._scheme)[0] for p, e, _ in rows])
    for mode in ("transfer", "paper"):
        batch = model.target_shapes(shapes, [e for _, e, _ in rows], [t for _, _, t in rows], mode=mode)
        for k, (_, e, t) in enumerate(rows):
            np.testing.assert_allclose(batch[k], model.target_shape(shapes[k], e, t, mode=mode), atol=1e-9)
