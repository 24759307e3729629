"""The synthesis view's side panel: every control of a :class:`~gui.synthesis_state.SynthesisState`.

:class:`SynthesisControlsPanel` holds the photo's expression, mode, kernel and skin detail, one strength slider per base
expression *of the model* (rebuilt when the model changes) and the master strength, the copied expression's box,
a factor slider per face region, the overlay switches, the view's buttons and its status lines. Sliders and choices
write to the state; the panel follows the state's events (its widgets never hold state of their own). Buttons that
act on the view (open, before, reset, copy, export) are connected by the view.
"""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFormLayout, QGridLayout, QGroupBox, QHBoxLayout, QLabel,
                               QPushButton, QSlider, QVBoxLayout, QWidget)

from engine.constants import MAX_STRENGTH, SYNTHESIS_MODES
from engine.expressions.regions import MAX_REGION_STRENGTH, REGIONS
from engine.warping.skin_detail import MAX_DETAIL
from engine.workflows.workflow import AUTO_MIN_CONFIDENCE
from gui.synthesis_state import SynthesisEvent, SynthesisState, source_expressions
from gui.zoom_view import MAX_ZOOM

#: Slider ticks per unit of strength (sliders are integers).
TICKS = 100
#: The zoom buttons: name → (key, what it shows).
ZOOMS = {"fit": ("F", "the whole photo"), "face": ("Z", "the face"), "mouth": ("M", "the mouth, as asked and as shown"),
         "eyes": ("E", "both eyes and brows"), "100%": ("1", "one screen pixel per photo pixel"),
         "200%": ("2", "two screen pixels per photo pixel (pixels drawn as blocks)")}


def _kernel_names() -> tuple[str, ...]:
    from engine.warping.rbf import KERNELS

    return tuple(KERNELS)


class SynthesisControlsPanel(QWidget):
    """The controls of a :class:`SynthesisState`, in the synthesis view's side panel."""

    #: The panel's widgets the view offers under the same names (the window, the CLI and scripts use them).
    WIDGETS = ("open_button", "source_box", "mode_box", "kernel_box", "detail_slider", "detail_value", "recognised_label", "sliders", "master",
               "strengths_box", "copy_button", "like_remove", "like_label", "like_slider", "like_box",
               "region_sliders", "regions_box", "zoom_buttons", "zoom_label", "split_box", "landmarks_box",
               "grid_box", "before_button", "reset_button", "applied_label", "status", "export_image_button",
               "export_landmarks_button", "export_animation_button")

    def __init__(self, state: SynthesisState, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.state = state
        self.key_filter = None  # the view's event filter (Space: before), installed on sliders built later
        self.open_button = QPushButton("Open photo…", self)
        self.open_button.setToolTip("a photo; its landmarks from NAME.pts beside it, else an ASM fit")
        self.source_box = QComboBox(self)
        self.source_box.addItems(list(source_expressions(self.state.model)))
        self.source_box.setToolTip("the expression the photo shows")
        self.mode_box = QComboBox(self)
        self.mode_box.addItems(list(SYNTHESIS_MODES))
        self.mode_box.setToolTip("transfer: move the face by the model's expression change; paper: Yu & Li's rebuild")
        self.kernel_box = QComboBox(self)
        self.kernel_box.addItems(list(_kernel_names()))
        self.kernel_box.setToolTip("radial basis function of the warp")
        self.recognised_label = QLabel("", self)
        self.recognised_label.setVisible(False)  # only when a photo's expression was recognised
        source_row = QHBoxLayout()
        source_row.setContentsMargins(0, 0, 0, 0)
        source_row.addWidget(self.source_box, 1)
        source_row.addWidget(self.recognised_label)  # beside the choice: the panel has no height to spare
        form = QFormLayout()
        form.addRow("Photo shows", source_row)
        form.addRow("Mode", self.mode_box)
        form.addRow("Kernel", self.kernel_box)
        # the skin detail's strength: the preview and every export render at it
        self.detail_slider = QSlider(Qt.Orientation.Horizontal, self)
        self.detail_slider.setObjectName("detail")
        self.detail_slider.setRange(0, int(MAX_DETAIL * TICKS))
        self.detail_slider.setSingleStep(5)
        self.detail_slider.setPageStep(TICKS // 4)
        self.detail_slider.setTickInterval(TICKS)
        self.detail_slider.setTickPosition(QSlider.TickPosition.TicksBelow)
        self.detail_slider.setValue(TICKS)
        self.detail_slider.setToolTip("skin detail: the folds, furrows and creases the expression puts in the skin "
                                      "(learnt from photos where the model has them), × this; 0 the warp alone, "
                                      "1 as measured, up to 3; the exports use it too")
        self.detail_value = QLabel("1.00", self)
        self.detail_value.setMinimumWidth(30)
        self.detail_slider.valueChanged.connect(lambda v: self.state.update(detail=v / TICKS))
        detail_row = QHBoxLayout()
        detail_row.setContentsMargins(0, 0, 0, 0)
        detail_row.addWidget(self.detail_slider, 1)
        detail_row.addWidget(self.detail_value)
        form.addRow("Skin detail", detail_row)

        self.sliders: dict[str, QSlider] = {}
        self._value_labels: dict[str, QLabel] = {}
        self._slider_grid = QGridLayout()
        self._name_labels: dict[str, QLabel] = {}
        self.master = self._slider("master")
        self.master.setToolTip("multiplies every strength (capped at the maximum strength)")
        self.master.valueChanged.connect(lambda v: self.state.update(master=v / TICKS))
        self._build_sliders()
        self.strengths_box = QGroupBox("Strengths (0 neutral · 0.5 moderate · 1 extreme · 1.5)", self)
        self.strengths_box.setLayout(self._slider_grid)

        # -- an expression copied from another face, on top of the blend ----------------------------------------
        self.copy_button = QPushButton("Copy expression from photo…", self)
        self.copy_button.setToolTip("a photo (its landmarks from NAME.pts beside it, else an ASM fit) or a landmark "
                                    "file: the expression it shows, measured from its own estimated neutral face, "
                                    "given to this face")
        self.like_remove = QPushButton("Remove", self)
        self.like_remove.setToolTip("stop copying the expression")
        self.like_label = QLabel("none", self)
        self.like_label.setWordWrap(True)
        self.like_slider = self._slider("like")
        self._name_labels["like"].setText("strength")
        self.like_slider.setToolTip("strength of the copied expression: 1 as the reference shows it")
        self.like_slider.valueChanged.connect(lambda v: self.state.set_like_strength(v / TICKS))
        like_grid = QGridLayout()
        like_grid.addWidget(self.copy_button, 0, 0, 1, 2)
        like_grid.addWidget(self.like_remove, 0, 2)
        like_grid.addWidget(self.like_label, 1, 0, 1, 3)
        like_grid.addWidget(self._name_labels["like"], 2, 0)
        like_grid.addWidget(self.like_slider, 2, 1)
        like_grid.addWidget(self._value_labels["like"], 2, 2)
        like_grid.setColumnStretch(1, 1)
        self.like_box = QGroupBox("Copied expression", self)
        self.like_box.setLayout(like_grid)

        # -- a factor per face region on top of the expression ----------------------------------------------------
        self.region_sliders: dict[str, QSlider] = {}
        self._region_values: dict[str, QLabel] = {}
        region_grid = QGridLayout()
        for k, name in enumerate(REGIONS):
            r = QSlider(Qt.Orientation.Horizontal, self)
            r.setObjectName(f"region-{name}")
            r.setRange(0, int(MAX_REGION_STRENGTH * TICKS))
            r.setSingleStep(5)
            r.setPageStep(TICKS // 4)
            r.setValue(TICKS)
            r.setToolTip(f"{name}: the movement × this factor (0 holds the region still, 1 as the expression "
                         "says, 2 doubles it), blended smoothly into the neighbouring regions")
            r.valueChanged.connect(lambda v, n=name: self.state.set_regions({n: v / TICKS}))
            value = self._region_values[name] = QLabel("1.00", self)
            value.setMinimumWidth(30)
            row, col = divmod(k, 2)
            region_grid.addWidget(QLabel(name, self), row, 3 * col)
            region_grid.addWidget(r, row, 3 * col + 1)
            region_grid.addWidget(value, row, 3 * col + 2)
            self.region_sliders[name] = r
        self.regions_box = QGroupBox("Regions (× movement: 0 still · 1 as is · 2)", self)
        self.regions_box.setLayout(region_grid)

        # -- how the photo is shown: zoom, split, overlays -----------------------------------------------------
        self.zoom_buttons: dict[str, QPushButton] = {}
        zoom_row = QHBoxLayout()
        zoom_row.setSpacing(2)
        for name, (key, tip) in ZOOMS.items():
            b = self.zoom_buttons[name] = QPushButton(name.capitalize() if name[0].isalpha() else name, self)
            b.setObjectName(f"zoom-{name}")
            b.setToolTip(f"{tip} ({key})")
            b.setMinimumWidth(10)
            zoom_row.addWidget(b)
        self.zoom_label = QLabel("", self)
        # as wide as the widest zoom it can say ("4000 %" ran into the 200 % button)
        self.zoom_label.setMinimumWidth(self.zoom_label.fontMetrics().horizontalAdvance(f"{100 * MAX_ZOOM:.0f} %") + 4)
        self.zoom_label.setAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
        self.zoom_label.setToolTip("screen pixels per photo pixel; the wheel zooms at the cursor, a drag pans")
        zoom_row.addWidget(self.zoom_label)
        self.split_box = QCheckBox("Split", self)
        self.split_box.setToolTip("the original left of a divider, the synthesis right of it (drag the divider; S)")
        self.landmarks_box = QCheckBox("Landmarks", self)
        self.landmarks_box.setToolTip("the landmarks the frame shows; where it shows less than asked, the asked "
                                      "ones as white rings")
        self.grid_box = QCheckBox("Deformation grid", self)
        self.before_button = QPushButton("Before (hold Space)", self)
        self.reset_button = QPushButton("Reset strengths", self)
        self.reset_button.setToolTip("every strength to 0 (the copied expression's too), master and regions to 1")
        self.applied_label = QLabel("", self)
        self.applied_label.setWordWrap(True)
        self.status = QLabel("", self)
        self.status.setStyleSheet("color: #555;")
        self.status.setWordWrap(True)
        self.export_image_button = QPushButton("Export image…", self)
        self.export_landmarks_button = QPushButton("Export landmarks…", self)
        self.export_animation_button = QPushButton("Export animation…", self)
        overlays = QHBoxLayout()
        overlays.addWidget(self.split_box)
        overlays.addWidget(self.landmarks_box)
        overlays.addWidget(self.grid_box)
        exports = QGridLayout()
        exports.addWidget(self.export_image_button, 0, 0)
        exports.addWidget(self.export_landmarks_button, 0, 1)
        exports.addWidget(self.export_animation_button, 1, 0, 1, 2)

        side = QVBoxLayout(self)
        side.addWidget(self.open_button)
        side.addLayout(form)
        side.addWidget(self.strengths_box)
        side.addWidget(self.like_box)
        side.addWidget(self.regions_box)
        side.addLayout(zoom_row)
        side.addLayout(overlays)
        buttons = QHBoxLayout()
        buttons.addWidget(self.before_button)
        buttons.addWidget(self.reset_button)
        side.addLayout(buttons)
        side.addWidget(self.applied_label)
        side.addStretch(1)
        side.addLayout(exports)
        side.addWidget(self.status)

        self.source_box.currentTextChanged.connect(lambda t: self.state.update(source=t))
        self.mode_box.currentTextChanged.connect(lambda t: self.state.update(mode=t))
        self.kernel_box.currentTextChanged.connect(lambda t: self.state.update(kernel=t))
        self.state.add_observer(self._on_state)
        self.sync()
        self.set_enabled(False)

    # -- the sliders (one per base expression the model offers) -----------------------------------------------
    def _slider(self, name: str) -> QSlider:
        s = QSlider(Qt.Orientation.Horizontal, self)
        s.setObjectName(f"strength-{name}")
        s.setRange(0, int(MAX_STRENGTH * TICKS))
        s.setSingleStep(5)
        s.setPageStep(TICKS // 4)
        s.setTickInterval(TICKS // 2)
        s.setTickPosition(QSlider.TickPosition.TicksBelow)
        self._value_labels[name] = label = QLabel("", self)
        label.setMinimumWidth(36)
        self._name_labels[name] = QLabel(name, self)
        return s

    def _build_sliders(self) -> None:
        """One row per expression on offer (rebuilt when the model changes), the master strength last."""
        for name in list(self.sliders):
            for w in (self.sliders.pop(name), self._value_labels.pop(name), self._name_labels.pop(name)):
                self._slider_grid.removeWidget(w)
                w.deleteLater()
        for row, name in enumerate(self.state.expressions):
            s = self.sliders[name] = self._slider(name)
            s.valueChanged.connect(lambda v, n=name: self.state.set_strengths({n: v / TICKS}))
            if self.key_filter is not None:
                s.installEventFilter(self.key_filter)  # Space means "before" on a new slider too
            self._slider_grid.addWidget(self._name_labels[name], row, 0)
            self._slider_grid.addWidget(s, row, 1)
            self._slider_grid.addWidget(self._value_labels[name], row, 2)
        row = len(self.state.expressions)
        for col, w in enumerate((self._name_labels["master"], self.master, self._value_labels["master"])):
            self._slider_grid.addWidget(w, row, col)

    def _offer_sources(self) -> None:
        """The "Photo shows" choices: the expressions of the model in use."""
        model = self.state.preview.model if self.state.preview is not None else self.state.model
        self.source_box.blockSignals(True)
        self.source_box.clear()
        self.source_box.addItems(list(source_expressions(model)))
        self.source_box.blockSignals(False)

    def sync(self) -> None:
        """Show the state's controls (signals blocked: the widgets follow the state, they do not edit it here)."""
        p = self.state.params
        for name, s in self.sliders.items():
            value = float(p.strengths.get(name, 0.0))
            s.blockSignals(True)
            s.setValue(int(round(value * TICKS)))
            s.blockSignals(False)
            self._value_labels[name].setText(f"{value:.2f}")
        self.master.blockSignals(True)
        self.master.setValue(int(round(p.master * TICKS)))
        self.master.blockSignals(False)
        self._value_labels["master"].setText(f"{p.master:.2f}")
        self.detail_slider.blockSignals(True)
        self.detail_slider.setValue(int(round(p.detail * TICKS)))
        self.detail_slider.blockSignals(False)
        self.detail_value.setText(f"{p.detail:.2f}")
        for box, text in ((self.source_box, p.source), (self.mode_box, p.mode), (self.kernel_box, p.kernel)):
            box.blockSignals(True)
            box.setCurrentText(text)
            box.blockSignals(False)
        for name, r in self.region_sliders.items():
            value = float(p.regions.get(name, 1.0))
            r.blockSignals(True)
            r.setValue(int(round(value * TICKS)))
            r.blockSignals(False)
            self._region_values[name].setText(f"{value:.2f}")
        self.like_slider.blockSignals(True)
        self.like_slider.setValue(int(round(p.like_strength * TICKS)) if p.like is not None else 0)
        self.like_slider.blockSignals(False)
        self._value_labels["like"].setText(f"{p.like_strength:.2f}" if p.like is not None else "")
        self.like_label.setText(self.like_text())
        self._enable_copy()

    def like_text(self) -> str:
        """What the copied-expression box says: the reference and the expression it was taken to show."""
        like = self.state.params.like
        if like is None:
            return "none: copy the expression of another photo or landmark file"
        found = like.recognition
        how = "" if found is None else (f", recognised {found.confidence:.0%}" if found.expression == like.source
                                        else f", unsure {found.confidence:.0%}")
        return f"{like.name or 'reference'}: {like.source}{how}, measured from its own neutral face"

    def _enable_copy(self) -> None:
        """The copy controls follow the photo (copying needs one) and the reference (its slider needs one); the
        region sliders follow the regions the model's scheme has."""
        on = self.state.subject is not None
        has_like = self.state.params.like is not None
        self.copy_button.setEnabled(on)
        self.like_remove.setEnabled(on and has_like)
        self.like_slider.setEnabled(on and has_like)
        offered = self.state.regions if on else ()
        for name, r in self.region_sliders.items():
            r.setEnabled(name in offered)

    def set_enabled(self, on: bool) -> None:
        """Enable the controls that need a photo (``on``: one is open)."""
        for w in (*self.sliders.values(), *self.zoom_buttons.values(), self.master, self.source_box,
                  self.mode_box, self.kernel_box, self.detail_slider, self.split_box, self.before_button, self.export_image_button,
                  self.export_landmarks_button, self.export_animation_button):
            w.setEnabled(on)
        self._enable_copy()

    def show_recognition(self) -> None:
        """Beside "Photo shows": how sure the recognition of the photo's expression was (hidden without one)."""
        r = self.state.recognition
        if r is None:
            self.recognised_label.setText("")
        else:
            unsure = self.state.params.source != r.expression
            self.recognised_label.setText(f"{'unsure' if unsure else 'recognised'} {r.confidence:.0%}")
            if hasattr(r, "taken"):  # read from the face's pixels and landmarks together: it says why
                self.recognised_label.setToolTip(
                    f"{r.expression} (strength {r.strength:.2f}) read from the face (appearance "
                    f"{r.appearance_base}, landmarks {r.shape.expression}): {r.taken()[1]}. "
                    "Pick another expression above if it is wrong.")
            else:
                self.recognised_label.setToolTip(
                    f"{r.expression} (strength {r.strength:.2f}) recognised from the landmarks with confidence "
                    f"{r.confidence:.0%}" + (f"; below {AUTO_MIN_CONFIDENCE:.0%}, so the photo is taken as neutral"
                                             if unsure else "") + ". Pick another expression above if it is wrong.")
        self.recognised_label.setVisible(r is not None)

    # -- the state's events ---------------------------------------------------------------------------------
    def _on_state(self, event: SynthesisEvent) -> None:
        if event is SynthesisEvent.EXPRESSIONS:
            self._build_sliders()
            self._offer_sources()
            self.set_enabled(self.state.subject is not None)
            self.sync()
        elif event is SynthesisEvent.PARAMS:
            self.sync()
        elif event is SynthesisEvent.SUBJECT:
            self.show_recognition()
            self.sync()
            self.set_enabled(True)
