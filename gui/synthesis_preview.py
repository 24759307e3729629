"""Synthesis previews: slider state in, paint-ready frames out (the exact path the GUI paints and
``mien bench preview`` times).

:class:`SynthesisPreview` keeps the engine sessions (:class:`engine.warping.synthesis.SynthesisSession`, fast warp path)
of one photo and shape and turns :class:`~gui.synthesis_state.SynthesisParams` into a :class:`PreviewFrame`: the engine
result and its ``QImage``. It runs on a :class:`~gui.worker.PreviewWorker` thread; :class:`SynthesisRequest` is what the
synthesis view submits (the preview travels with the request, so a frame always belongs to its own photo).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
from PySide6.QtGui import QImage

from gui.photo_view import qimage_from_array
from gui.synthesis_state import SynthesisParams

#: Engine sessions kept per photo (one per source/mode/kernel combination in use), least recently used dropped.
MAX_SESSIONS = 4


@dataclass(frozen=True)
class PreviewFrame:
    """One rendered preview: the controls it shows, the engine result, the paint-ready image and how long it took."""

    params: SynthesisParams
    result: Any  # engine.warping.synthesis.SynthesisResult
    qimage: QImage
    seconds: float

    @property
    def foldover(self) -> bool:
        """Whether the map applied folds over somewhere (the preview is then unreliable there)."""
        return bool(self.result.foldover)


class SynthesisPreview:
    """Slider state → preview frame for one photo and shape; keeps the engine sessions of the last
    :data:`MAX_SESSIONS` (source, mode, kernel) combinations used."""

    def __init__(self, image: np.ndarray, shape: np.ndarray, model: Any = None) -> None:
        from engine.expressions.expression import load_default_expression_model

        self.image = image
        self.shape = np.asarray(shape, dtype=float)
        self.model = model if model is not None else load_default_expression_model()
        self._sessions: OrderedDict[tuple[str, str, str], Any] = OrderedDict()  # most recently used last
        self._targets: dict[tuple[str, str], Any] = {}  # (source, mode) → engine.expressions.targets.Targets
        self._twins: dict[tuple[str, str, str], tuple[Any, Any]] = {}  # key → (session, its twin at another detail)
        self._lock = threading.Lock()

    def session(self, params: SynthesisParams):
        """The cached :class:`engine.warping.synthesis.SynthesisSession` for these controls (at their skin detail:
        a twin of the session sharing its set-up, :meth:`~engine.warping.synthesis.SynthesisSession.with_detail`)."""
        from engine.warping.synthesis import SynthesisSession

        key = (params.source, params.mode, params.kernel)
        with self._lock:
            s = self._sessions.get(key)
            if s is None:
                s = SynthesisSession(self.image, self.shape, self.model, source=params.source, mode=params.mode,
                                     kernel=params.kernel)
                self._sessions[key] = s
                while len(self._sessions) > MAX_SESSIONS:  # each holds a warp grid (tens of MB at 12 MP)
                    old, _ = self._sessions.popitem(last=False)
                    self._twins.pop(old, None)
            self._sessions.move_to_end(key)
            if s.detail != params.detail:
                twin = self._twins.get(key)
                if twin is None or twin[0] is not s or twin[1].detail != params.detail:
                    self._twins[key] = twin = (s, s.with_detail(params.detail))
                s = twin[1]
            return s

    def targets(self, params: SynthesisParams):
        """The cached :class:`engine.expressions.targets.Targets` (controls → target shape) for these controls' source
        and mode."""
        from engine.expressions.targets import Targets

        key = (params.source, params.mode)
        session = self.session(params)
        with self._lock:
            t = self._targets.get(key)
            if t is None:
                t = self._targets[key] = Targets(self.model, session.shape, params.source, params.mode)
            return t

    def result(self, params: SynthesisParams, *, exact: bool = False, view: Any = None):
        """The engine's render of ``params`` (blend, copied expression, region factors): a ``SynthesisResult``."""
        from engine.expressions.targets import render_request

        return render_request(self.session(params), params.request(), exact=exact, view=view,
                              targets=self.targets(params))

    def render(self, params: SynthesisParams, *, exact: bool = False, view: Any = None) -> PreviewFrame:
        """Render the preview for ``params`` (fast warp path unless ``exact``), ready to paint; ``view`` (an
        :class:`engine.warping.synthesis.View`) renders only the part of the photo shown, at the resolution shown."""
        t0 = time.perf_counter()
        result = self.result(params, exact=exact, view=view)
        qimg = qimage_from_array(result.image)
        return PreviewFrame(params, result, qimg, time.perf_counter() - t0)

    def animation(self, params: SynthesisParams, n_frames: int, *, exact: bool = False):
        """``n_frames`` engine results from the photo as it is (frame 0) to ``params``
        (:meth:`engine.expressions.targets.Targets.frames`)."""
        session = self.session(params)
        for target in self.targets(params).frames(params.request(), n_frames):
            yield session.render_shape(target, exact=exact)


@dataclass(frozen=True, eq=False)
class SynthesisRequest:
    """One preview to render off the GUI thread: the photo's preview engine and the controls."""

    preview: SynthesisPreview
    params: SynthesisParams
    view: Any = None  # engine.warping.synthesis.View: the part of the photo shown and its scale (None: all, 1:1)

    def render(self) -> PreviewFrame:
        """Worker thread: the frame."""
        return self.preview.render(self.params, view=self.view)
