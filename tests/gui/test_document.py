"""The Qt-free labelling document: placement order, states, one diff per drag, undo/redo, serialisation."""

from __future__ import annotations

import numpy as np
import pytest

from gui.document import LandmarkDocument, Mode, PointState


@pytest.fixture
def doc(face78):
    return LandmarkDocument(face78)


def test_place_advances_to_the_next_missing_point_and_wraps(doc):
    assert doc.current == 0
    doc.place(5, (1.0, 2.0))
    assert doc.current == 6
    for _ in range(doc.n_points - 6):
        doc.place_current((3.0, 4.0))
    assert doc.current == 0  # wrapped round to the first missing point
    for _ in range(5):
        doc.place_current((5.0, 6.0))
    assert doc.current is None and doc.is_complete
    assert doc.place_current((0.0, 0.0)) is None


def test_every_edit_is_one_diff_and_undo_redo_restore_exactly(doc, rng):
    snapshots = [np.array(doc.points)]
    for k in range(10):
        doc.place_current(tuple(rng.uniform(0, 500, 2)))
        snapshots.append(np.array(doc.points))
    doc.skip_current()
    doc.nudge((1.0, -10.0), [3, 4])
    assert len(doc.history.done) == 12
    after = np.array(doc.points), doc.states
    for _ in range(12):
        assert doc.undo()
    assert not doc.undo()
    np.testing.assert_array_equal(doc.points, snapshots[0])
    assert doc.count(PointState.MISSING) == doc.n_points
    for _ in range(12):
        assert doc.redo()
    np.testing.assert_array_equal(doc.points, after[0])
    assert doc.states == after[1]


def test_a_drag_records_one_diff_however_many_moves(doc):
    doc.place(0, (10.0, 10.0))
    doc.place(1, (20.0, 10.0))
    doc.begin_drag([0, 1])
    for k in range(1, 30):
        doc.drag_to((k * 0.5, -k * 0.25))
    diff = doc.end_drag()
    assert len(doc.history.done) == 3
    np.testing.assert_allclose(diff.before_points, [[10, 10], [20, 10]])
    np.testing.assert_allclose(doc.points[:2], [[24.5, 2.75], [34.5, 2.75]])
    doc.undo()
    np.testing.assert_allclose(doc.points[:2], [[10, 10], [20, 10]])


def test_empty_edits_record_nothing(doc):
    doc.begin_drag([0])  # nothing placed: nothing to drag
    doc.drag_to((5.0, 5.0))
    assert doc.end_drag() is None
    assert doc.delete([7]) is None and doc.accept() is None and doc.nudge((1.0, 0.0), [2]) is None
    assert doc.history.done == []


def test_suggestions_never_overwrite_placed_points_and_moving_confirms(doc):
    doc.place(0, (1.0, 1.0))
    proposal = np.full((doc.n_points, 2), 50.0)
    doc.suggest(proposal, "auto-fit")
    assert doc.state(0) == PointState.PLACED and tuple(doc.points[0]) == (1.0, 1.0)
    assert doc.count(PointState.SUGGESTED) == doc.n_points - 1
    assert doc.current is None  # every point has a (suggested) position now
    doc.nudge((1.0, 0.0), [3])
    assert doc.state(3) == PointState.PLACED  # moving a suggestion confirms it
    doc.accept([4, 5])
    assert doc.count(PointState.SUGGESTED) == doc.n_points - 4


def test_occluded_marking_and_pending_occluded_placement(doc):
    doc.toggle_occluded()  # nothing selected, point 0 unplaced: the next placement is occluded
    doc.place_current((3.0, 3.0))
    assert doc.state(0) == PointState.OCCLUDED
    doc.select([0])
    doc.toggle_occluded()
    assert doc.state(0) == PointState.PLACED
    doc.begin_drag([0]); doc.drag_to((1.0, 1.0)); doc.end_drag()
    doc.toggle_occluded([0])
    doc.begin_drag([0]); doc.drag_to((1.0, 1.0)); doc.end_drag()
    assert doc.state(0) == PointState.OCCLUDED  # dragging keeps an occluded point occluded


def test_observers_hear_changes(doc):
    heard = []
    doc.add_observer(heard.append)
    doc.place_current((1.0, 1.0))
    doc.select([0])
    doc.set_mode(Mode.EDIT)
    assert {"points", "current", "selection", "mode"} <= set(heard)


def test_round_trip_through_dict(doc, face78):
    doc.place(0, (1.5, 2.5))
    doc.skip_current()
    doc.toggle_occluded()
    doc.place_current((7.0, 8.0))
    doc.suggest(np.full((78, 2), 9.0), "x", mask=np.arange(78) == 40)
    again = LandmarkDocument.from_dict(face78, doc.to_dict())
    np.testing.assert_array_equal(again.points, doc.points)
    assert again.states == doc.states
    with pytest.raises(ValueError):
        LandmarkDocument.from_dict(face78, {**doc.to_dict(), "scheme": "ibug68"})


def test_auto_suggestions_join_the_edit_that_enables_them(doc, face78, einstein_shape):
    from engine.fitting.suggestions import derived_suggestions

    doc.auto_suggest = lambda pts: derived_suggestions(face78, pts)
    right_eye = [36, 37, 38, 39, 40, 41]  # the right pupil (68) is derived from these
    for i in right_eye[:-1]:
        doc.place(i, tuple(einstein_shape[i]))
    assert doc.state(68) == PointState.MISSING
    diff = doc.place(41, tuple(einstein_shape[41]))
    assert 68 in diff.indices and doc.state(68) == PointState.SUGGESTED
    np.testing.assert_allclose(doc.points[68], einstein_shape[68])
    doc.nudge((2.0, 0.0), right_eye)  # the suggestion follows its neighbours, in the same step
    np.testing.assert_allclose(doc.points[68], einstein_shape[68] + [2.0, 0.0])
    doc.undo()
    np.testing.assert_allclose(doc.points[68], einstein_shape[68])
    doc.undo()  # undoing the placement that enabled it removes the suggestion too
    assert doc.state(68) == PointState.MISSING and doc.state(41) == PointState.MISSING


def test_undo_makes_the_unplaced_point_current_and_redo_moves_on(doc):
    for k in range(4):
        doc.place_current((10.0 * k, 5.0))
    assert doc.current == 4
    doc.undo()
    assert doc.current == 3  # the point just taken back is the next to place
    doc.redo()
    assert doc.current == 4
