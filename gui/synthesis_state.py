"""The synthesis view's state, without Qt: the subject (photo and shape), the controls and the applied result.

:class:`SynthesisState` is to the synthesis view what :class:`~gui.document.LandmarkDocument` is to labelling:
widgets change it through its methods and observe it through :class:`SynthesisEvent` s; they never hold state of
their own. The controls are one frozen :class:`SynthesisParams` whose ``strengths`` map *the model's* base
expressions to strengths (a model that offers fewer expressions offers fewer sliders). The applied result is the
last rendered frame: what the photo on screen shows (``result.target_shape``), beside what was asked
(``result.requested_shape``).

What belongs to the photo and what to the whole run of the app: a new photo (:meth:`SynthesisState.set_subject`)
brings its own expression (``source``, recognised again) and drops the copied expression (``like``: it was
copied *onto that photo*; kept, the next photo — possibly the reference itself — would silently carry it); the
strengths, master, region factors, mode and kernel are the user's request and stay for every photo, so photos can
be compared under one expression. (The view keeps its overlays, the split and the kind of framing — face, mouth,
eyes — for the run; the zoom itself is framed anew on each photo.)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from engine.constants import BASE_EXPRESSIONS, EXPRESSIONS, MAX_STRENGTH, NEUTRAL
from engine.errors import MienError
from gui.observable import Observable

#: ``source`` that asks for the expression recognised on the face (:func:`engine.expressions.source.resolve_source`).
AUTO = "auto"


def offered_expressions(model: Any) -> tuple[str, ...]:
    """The base expressions ``model`` synthesises (one strength slider each; a model trained on a subset of the
    expressions offers only its own)."""
    return tuple(getattr(model, "base_expressions", BASE_EXPRESSIONS)) if model is not None else BASE_EXPRESSIONS


def source_expressions(model: Any) -> tuple[str, ...]:
    """The expressions a photo may show for ``model`` (the "Photo shows" choices)."""
    return tuple(getattr(model, "expressions", EXPRESSIONS)) if model is not None else EXPRESSIONS


def offered_regions(model: Any) -> tuple[str, ...]:
    """The face regions ``model``'s scheme has (one factor slider each): brows, eyes, mouth, jaw where named."""
    from engine.expressions.regions import REGIONS, region_points

    if model is None:
        return tuple(REGIONS)
    from engine.shapes.scheme import load_scheme

    return tuple(region_points(load_scheme(model.scheme)))


@dataclass(frozen=True)
class SynthesisParams:
    """The synthesis controls: strength per base expression, master strength, source expression, mode and kernel;
    a factor per face region on top (``regions``, missing = 1) and an expression copied from another face
    (``like``, an :class:`engine.expressions.targets.Reference`, at ``like_strength``); the skin detail's strength
    (``detail``, 0 … 3: 0 the warp alone) the preview and every export render at."""

    strengths: Mapping[str, float] = field(default_factory=dict)
    master: float = 1.0
    source: str = NEUTRAL
    mode: str = "transfer"
    kernel: str = "tps"
    regions: Mapping[str, float] = field(default_factory=dict)
    like: Any = None
    like_strength: float = 1.0
    detail: float = 1.0  # strength of the skin detail (engine.warping.skin_detail / learnt_detail); 0: the warp alone

    def targets(self) -> dict[str, float]:
        """The blend passed to the engine: each strength times the master, capped at MAX_STRENGTH (zeros included:
        they add nothing to the blend, and all zeros is the neutral face)."""
        return {name: min(float(s) * float(self.master), MAX_STRENGTH) for name, s in self.strengths.items()}

    def request(self):
        """What the engine renders (:class:`engine.expressions.targets.Request`): the blend, the copied expression at
        its strength times the master (capped like the others), the region factors."""
        from engine.expressions.targets import Request

        like = min(float(self.like_strength) * float(self.master), MAX_STRENGTH) if self.like is not None else 0.0
        return Request(self.targets(), self.like, like, dict(self.regions))

    def scaled(self, t: float) -> "SynthesisParams":
        """The same controls with the master strength multiplied by ``t``."""
        return self.replace(master=self.master * t)

    def replace(self, **changes) -> "SynthesisParams":
        """A copy with ``changes`` (field names of this class)."""
        for key in ("strengths", "regions"):
            if key in changes:
                changes[key] = dict(changes[key])
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True, eq=False)
class Subject:
    """The photo synthesised on: the image, its face's landmarks and a name for exports."""

    image: np.ndarray
    shape: np.ndarray  # (n_points, 2)
    name: str = ""
    folder: Path | None = None  # where the photo came from (file dialogs start there)


#: Landmarks shown further than this from where the blend asked (pixels) make the frame "not what was asked".
DIFFERS_PX = 1.0


@dataclass(frozen=True)
class AppliedMovement:
    """How the shown frame compares with the asked blend: the engine's global damping and per-region delivered
    shares, the largest landmark moves, and how far the furthest applied landmark is from its asked place."""

    damping: float  # the warp's last-resort global factor (1: none)
    delivered: Mapping[str, float]  # per region of the face, the share of the asked movement applied (engine's)
    applied_px: float  # largest landmark move in the frame (pixels)
    asked_px: float  # largest landmark move the model asked for (pixels)
    deviation_px: float  # largest distance between an applied landmark and its asked place (pixels)
    worst: int  # the landmark furthest from its asked place

    @property
    def differs(self) -> bool:
        """Whether the frame visibly shows less (or other) than was asked."""
        return self.damping < 1.0 or self.deviation_px > DIFFERS_PX

    def short_regions(self, below: float = 0.995) -> list[tuple[str, float]]:
        """The regions that got less than ``below`` of their asked movement, least first."""
        return sorted(((k, v) for k, v in self.delivered.items() if k != "all" and v < below), key=lambda kv: kv[1])


class SynthesisEvent(Enum):
    """What changed in a :class:`SynthesisState`."""

    SUBJECT = "subject"  # a new photo or shape, or a new model on the same photo: everything must be redrawn
    EXPRESSIONS = "expressions"  # the base expressions on offer changed (another model)
    PARAMS = "params"  # the controls changed: a new frame is needed
    RESULT = "result"  # a rendered frame was applied
    FAILED = "failed"  # the latest render failed (``error`` says why)



class SynthesisState(Observable[SynthesisEvent]):
    """Subject, controls and applied result of the synthesis view.

    ``preview_factory(image, shape, model)`` builds the object that renders frames (the GUI passes
    :class:`~gui.synthesis_preview.SynthesisPreview`, which depends on this module, never the other way round);
    it must offer ``session(params)``, which validates, and ``model``, the expression model in use.
    """

    def __init__(self, model: Any = None, *, preview_factory: Callable[..., Any]) -> None:
        super().__init__()
        self._model = model
        self._factory = preview_factory
        self.subject: Subject | None = None
        self.preview: Any = None
        self.frame: Any = None  # the applied frame (gui.synthesis_preview.PreviewFrame) or None
        self.error = ""
        self.recognition: Any = None  # a Recognition of the subject when its source was "auto"
        self._expressions = offered_expressions(model)
        self._params = SynthesisParams({name: 0.0 for name in self._expressions})

    # -- read access ---------------------------------------------------------------------------------------------
    @property
    def params(self) -> SynthesisParams:
        """The controls."""
        return self._params

    @property
    def expressions(self) -> tuple[str, ...]:
        """The base expressions on offer (the model's)."""
        return self._expressions

    @property
    def model(self) -> Any:
        """The expression model given, or None for the bundled default (``preview.model`` is the one in use)."""
        return self._model

    @property
    def result(self) -> Any:
        """The applied engine result (``engine.warping.synthesis.SynthesisResult``) or None."""
        return None if self.frame is None else self.frame.result

    @property
    def pending(self) -> bool:
        """Whether the frame shown is not yet the one of the current controls."""
        return self.subject is not None and (self.frame is None or self.frame.params != self._params)

    def movement(self) -> AppliedMovement | None:
        """Applied vs asked movement of the shown frame (None without one)."""
        r = self.result
        if r is None:
            return None
        m = r.moves()
        return AppliedMovement(float(getattr(r.warp, "damping", 1.0)), dict(getattr(r, "delivered", {}) or {}),
                               m.applied_px, m.asked_px, m.deviation_px, m.worst)

    # -- subject and model ---------------------------------------------------------------------------------------
    def _make_preview(self, image: np.ndarray, shape: np.ndarray, model: Any, source: str):
        preview = self._factory(image, shape, model)
        preview.session(self._params.replace(source=source))  # validates now (raises MienError), not on the worker
        return preview

    def set_subject(self, image: np.ndarray, shape: np.ndarray, *, source: str | None = None, name: str = "",
                    folder: Path | None = None) -> None:
        """Synthesise on ``image`` whose face has landmarks ``shape`` showing ``source`` (default: unchanged;
        ``"auto"``: the expression recognised from the face, kept in :attr:`recognition`); raises MienError (and
        changes nothing) when the model cannot synthesise on them."""
        recognition = None
        if source == AUTO:
            source, recognition = self._recognise(image, shape)
        source = self._params.source if source is None else source
        preview = self._make_preview(image, shape, self._model, source)
        self.preview = preview
        self.subject = Subject(image, preview.shape, name, None if folder is None else Path(folder))
        self.recognition = recognition
        self._params = self._params.replace(source=source, like=None, like_strength=1.0)  # the copy was onto that photo
        self.frame, self.error = None, ""
        self._offer(getattr(preview, "model", None) or self._model)  # the default model is known only now
        self._notify(SynthesisEvent.SUBJECT)

    def _offer(self, model: Any) -> bool:
        """Offer ``model``'s base expressions (strengths kept where still offered); True if they changed."""
        expressions = offered_expressions(model)
        if expressions == self._expressions:
            return False
        self._expressions = expressions
        old = self._params.strengths
        self._params = self._params.replace(strengths={n: float(old.get(n, 0.0)) for n in expressions})
        self._notify(SynthesisEvent.EXPRESSIONS)
        return True

    def _recognise(self, image: np.ndarray, shape: np.ndarray):
        """(source, recognition): the expression the face shows, read from its pixels and landmarks together (as
        ``mien synth --from auto`` reads it), or neutral when the recognition is unsure."""
        from engine.expressions.expression import load_default_expression_model
        from engine.expressions.source import resolve_source

        model = self._model if self._model is not None else load_default_expression_model()
        return resolve_source(AUTO, shape, model, image)

    def set_model(self, model: Any) -> None:
        """Synthesise with ``model`` from now on; an open photo is rebuilt with it. Raises MienError (keeping the
        model in use) when it cannot synthesise on the open photo."""
        if self.subject is not None:
            preview = self._make_preview(self.subject.image, self.subject.shape, model, self._params.source)
        self._model = model
        if self._params.like is not None:  # the reference was split into neutral + expression by the old model
            self._params = self._params.replace(like=None, like_strength=1.0)
        changed = self._offer(model if self.subject is None else preview.model)
        if self.subject is not None:
            self.preview = preview
            self.frame, self.error = None, ""
            self._notify(SynthesisEvent.SUBJECT)
        elif changed:
            self._notify(SynthesisEvent.PARAMS)

    # -- controls ------------------------------------------------------------------------------------------------
    def update(self, **changes) -> None:
        """Change controls (``master=…``, ``source=…``, ``mode=…``, ``kernel=…``, ``strengths={…}`` merged,
        ``regions={…}`` replaced, ``like=…``, ``like_strength=…``, ``detail=…`` 0 … 3)."""
        if "detail" in changes:
            from engine.warping.skin_detail import check_detail

            changes["detail"] = check_detail(changes["detail"])
        if "strengths" in changes:
            strengths = dict(self._params.strengths)
            for name, s in changes["strengths"].items():
                if name not in self._expressions:
                    raise MienError(f"unknown expression {name!r}; expected one of: {', '.join(self._expressions)}")
                s = float(s)
                if not 0.0 <= s <= MAX_STRENGTH:
                    raise MienError(f"strength of {name} {s:g} outside 0 … {MAX_STRENGTH:g}")
                strengths[name] = s
            changes["strengths"] = strengths
        params = self._params.replace(**changes)
        if params != self._params:
            self._params = params
            self._notify(SynthesisEvent.PARAMS)

    def set_strengths(self, strengths: Mapping[str, float], master: float | None = None) -> None:
        """Set some strengths (and the master strength)."""
        changes: dict[str, Any] = {"strengths": strengths}
        if master is not None:
            changes["master"] = float(master)
        self.update(**changes)

    def reset_strengths(self) -> None:
        """Every strength to 0 (the copied expression's too), master and every region factor to 1."""
        self.update(strengths={n: 0.0 for n in self._expressions}, master=1.0, regions={},
                    like_strength=0.0 if self._params.like is not None else 1.0)

    # -- regions and a copied expression -------------------------------------------------------------------------
    @property
    def regions(self) -> tuple[str, ...]:
        """The face regions the model in use has (a factor slider each)."""
        return offered_regions(self.preview.model if self.preview is not None else self._model)

    def set_regions(self, factors: Mapping[str, float]) -> None:
        """Set some region factors (0 holds the region still, 1 moves it as the expression says, 2 doubles it)."""
        from engine.expressions.regions import MAX_REGION_STRENGTH

        regions = dict(self._params.regions)
        for name, v in factors.items():
            if name not in self.regions:
                raise MienError(f"unknown region {name!r}; this model's scheme has: {', '.join(self.regions)}")
            v = float(v)
            if not 0.0 <= v <= MAX_REGION_STRENGTH:
                raise MienError(f"factor of {name} {v:g} outside 0 … {MAX_REGION_STRENGTH:g}")
            if v == 1.0:
                regions.pop(name, None)  # 1 is "as the expression says": the same controls as no factor
            else:
                regions[name] = v
        self.update(regions=regions)

    def set_like(self, reference: Any, strength: float = 1.0) -> None:
        """Copy the expression of ``reference`` (an :class:`engine.expressions.targets.Reference` read with the model in
        use) at ``strength`` on top of the blend; None removes it."""
        strength = float(strength)
        if not 0.0 <= strength <= MAX_STRENGTH:
            raise MienError(f"strength of the copied expression {strength:g} outside 0 … {MAX_STRENGTH:g}")
        self.update(like=reference, like_strength=strength if reference is not None else 1.0)

    def set_like_strength(self, strength: float) -> None:
        """The copied expression's strength (1 = as the reference shows it)."""
        if self._params.like is None:
            raise MienError("no copied expression: copy one from a photo first")
        self.set_like(self._params.like, strength)

    def reference_model(self) -> Any:
        """The expression model a reference must be read with (the one in use; the bundled one by default)."""
        if self.preview is not None:
            return self.preview.model
        if self._model is not None:
            return self._model
        from engine.expressions.expression import load_default_expression_model

        return load_default_expression_model()

    # -- results -------------------------------------------------------------------------------------------------
    def apply(self, frame: Any) -> None:
        """A rendered frame arrived: it is what the view shows from now on."""
        self.frame, self.error = frame, ""
        self._notify(SynthesisEvent.RESULT)

    def fail(self, message: str) -> None:
        """The latest render failed."""
        self.error = message
        self._notify(SynthesisEvent.FAILED)
