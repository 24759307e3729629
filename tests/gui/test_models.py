"""The Qt-free models behind the inspector and synthesis views: FitSession and SynthesisState, driven without Qt."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from engine.errors import MienError
from engine.shapes.scheme import load_scheme
from gui.fit_session import FitEvent, FitSession, FitStart
from gui.synthesis_state import SynthesisEvent, SynthesisParams, SynthesisState

ROOT = Path(__file__).resolve().parents[2]


def test_the_models_import_no_qt():
    code = ("import sys, gui.fit_session, gui.synthesis_state, gui.document\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('PySide6', 'shiboken6')]\n"
            "print(','.join(bad)); sys.exit(1 if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stdout + res.stderr


def fake_fit(shape: np.ndarray, n_steps: int, detection=None):
    """A stand-in for engine.fitting.fit_result.FitResult: ``n_steps`` history steps walking to ``shape``."""
    steps = tuple(SimpleNamespace(level=0, iteration=k, n_moved=n_steps - k, shape=shape + (n_steps - 1 - k))
                  for k in range(n_steps))
    return SimpleNamespace(shape=shape, history=steps, detection=detection, quality=np.zeros(len(shape)))


@pytest.fixture
def session(einstein_shape):
    s = FitSession(load_scheme("face78"))
    events = []
    s.add_observer(events.append)
    s.events = events
    s.open(Path("face.jpg"), np.zeros((10, 10, 3), np.uint8), manual=einstein_shape, manual_origin="face.pts")
    return s


def test_refits_keep_the_first_fits_history_for_the_replay(session, einstein_shape):
    first = fake_fit(einstein_shape + 3.0, 5)
    session.add_fit(first, FitStart.DETECTOR)
    session.pin(8, (100.0, 200.0))
    refit_shape = session.shape.copy()
    session.add_fit(fake_fit(refit_shape, 2), FitStart.REFIT, session.pinned)
    assert session.n_steps == 7 and len(session.fits) == 2
    session.set_replay(0)
    assert session.replay_step().fit_index == 0 and np.array_equal(session.shown_shape(), first.history[0].shape)
    session.set_replay(6)
    assert session.replay_step().fit_index == 1 and session.replay_step().record.pinned == {8: (100.0, 200.0)}
    session.set_replay(7)  # past the end: the final, corrected fit
    assert session.replay is None and np.array_equal(session.shown_shape(), session.shape)
    session.restart()  # a fresh start (a new box) forgets the old search
    assert session.fits == [] and session.n_steps == 0 and session.pinned == {}


def test_comparison_follows_the_shape_the_replay_and_an_accepted_labelling(session, einstein_shape):
    fitted = einstein_shape + [4.0, -3.0]  # every point 5 px off
    session.add_fit(fake_fit(fitted, 3), FitStart.DETECTOR)
    eyes = np.hypot(*(einstein_shape[36] - einstein_shape[45]))
    assert session.comparison.nme == pytest.approx(5.0 / eyes)
    session.move_point(0, tuple(einstein_shape[0]))  # one point dragged onto the labelling
    assert session.comparison.errors[0] == pytest.approx(0.0)
    assert session.comparison.nme == pytest.approx(5.0 * (len(fitted) - 1) / len(fitted) / eyes)
    session.set_replay(0)  # a replayed step is compared, not the final fit
    assert session.comparison.errors[1] == pytest.approx(np.hypot(6.0, -1.0))
    session.set_replay(None)
    session.set_manual(session.shape.copy(), "face.pts (accepted)")  # accepted: the labelling is the fit now
    assert session.comparison.nme == 0.0 and session.manual_origin == "face.pts (accepted)"
    assert FitEvent.MANUAL in session.events and session.events[-1] is FitEvent.COMPARISON


def test_pins_survive_a_fit_that_was_running_when_they_were_set(session, einstein_shape):
    session.add_fit(fake_fit(einstein_shape, 2), FitStart.DETECTOR)
    session.pin(3, (1.0, 2.0))
    session.add_fit(fake_fit(einstein_shape + 1.0, 2), FitStart.REFIT, {})  # a refit requested before the pin
    assert tuple(session.shape[3]) == (1.0, 2.0) and session.pinned == {3: (1.0, 2.0)}
    session.unpin_all()
    assert session.pinned == {} and tuple(session.shape[3]) == (1.0, 2.0)


def test_correcting_without_a_fit_is_a_clear_error():
    with pytest.raises(MienError, match="no fit yet"):
        FitSession().pin(0, (1.0, 1.0))


class FakePreview:
    """Stands in for SynthesisPreview: validates the source like the engine does."""

    def __init__(self, image, shape, model):
        self.image, self.shape, self.model = image, np.asarray(shape, float), model

    def session(self, params: SynthesisParams):
        if params.source == "bogus":
            raise MienError("unknown expression 'bogus'")
        return self


def test_synthesis_state_controls_and_events():
    state = SynthesisState(preview_factory=FakePreview)
    events = []
    state.add_observer(events.append)
    assert set(state.params.strengths) == set(state.expressions) and state.params.master == 1.0
    state.set_subject(np.zeros((4, 4, 3)), np.ones((78, 2)), name="a.png")
    assert events == [SynthesisEvent.SUBJECT] and state.pending
    state.set_strengths({"happy": 0.8}, master=1.5)
    assert events[-1] is SynthesisEvent.PARAMS and state.params.targets()["happy"] == pytest.approx(1.2)
    n = len(events)
    state.set_strengths({"happy": 0.8})  # no change: no event
    assert len(events) == n
    with pytest.raises(MienError, match="unknown expression 'joy'"):
        state.set_strengths({"joy": 0.5})
    with pytest.raises(MienError, match="outside"):
        state.set_strengths({"happy": 2.0})
    with pytest.raises(MienError, match="bogus"):
        state.set_subject(np.zeros((4, 4, 3)), np.ones((78, 2)), source="bogus")
    assert state.subject.name == "a.png"  # a failed subject changes nothing
    state.reset_strengths()
    assert set(state.params.targets().values()) == {0.0} and state.params.master == 1.0


def test_a_model_offering_fewer_expressions_offers_fewer_strengths():
    state = SynthesisState(preview_factory=FakePreview)
    state.set_strengths({"happy": 0.7, "sad": 0.3})
    events = []
    state.add_observer(events.append)
    state.set_model(SimpleNamespace(base_expressions=("happy", "surprise"), scheme="face78"))
    assert state.expressions == ("happy", "surprise") and events[0] is SynthesisEvent.EXPRESSIONS
    assert dict(state.params.strengths) == {"happy": 0.7, "surprise": 0.0}  # kept where still on offer


def _result(source, asked, applied, damping, delivered=None):
    """An engine synthesis result (the warp reduced to its damping factor, all the view reads of it)."""
    from engine.warping.synthesis import SynthesisResult

    return SynthesisResult(np.zeros((1, 1, 3), np.uint8), source, applied, asked, SimpleNamespace(damping=damping),
                           delivered or {})


def test_movement_says_what_the_frame_applies_against_what_was_asked():
    state = SynthesisState(preview_factory=FakePreview)
    source = np.zeros((3, 2))
    asked = np.array([[0.0, 10.0], [3.0, 4.0], [0.0, 0.0]])
    result = _result(source, asked, 0.4 * asked, 0.4, {"all": 0.4, "mouth": 0.4})
    state.apply(SimpleNamespace(result=result, params=state.params))
    move = state.movement()
    assert (move.damping, move.applied_px, move.asked_px) == (0.4, pytest.approx(4.0), pytest.approx(10.0))
    assert move.deviation_px == pytest.approx(6.0) and move.worst == 0 and move.differs
    assert move.short_regions() == [("mouth", 0.4)]
    nudged = asked.copy()
    nudged[1] += [0.0, 2.0]  # one landmark made consistent, 2 px from where it was asked, no damping
    state.apply(SimpleNamespace(result=_result(source, asked, nudged, 1.0), params=state.params))
    assert state.movement().differs and state.movement().worst == 1
    full = _result(source, asked, asked, 1.0, {"all": 1.0})
    state.apply(SimpleNamespace(result=full, params=state.params))
    assert not state.movement().differs


def test_a_subset_model_offers_only_its_expressions_in_the_view(qtbot):
    """A model trained on a subset of the expressions offers sliders and sources for those only."""
    from gui.synthesis_view import SynthesisView

    subset = SimpleNamespace(base_expressions=("happy", "surprise"), scheme="face78",
                             expressions=("neutral", "happy-moderate", "happy-extreme", "surprise-extreme"))
    v = SynthesisView(state=SynthesisState(preview_factory=FakePreview))
    qtbot.addWidget(v)
    v.state.set_strengths({"sad": 0.4, "happy": 0.6})
    v.set_model(subset)
    assert list(v.sliders) == ["happy", "surprise"] and v.sliders["happy"].value() == 60
    assert [v.source_box.itemText(k) for k in range(v.source_box.count())] == list(subset.expressions)
    v.sliders["surprise"].setValue(30)
    assert v.params().strengths == {"happy": 0.6, "surprise": 0.3}
