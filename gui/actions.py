"""Every action and shortcut of the labelling GUI, in one table; :func:`build_actions` turns it into QActions.

``scope`` says which object runs the action (``window`` = :class:`~gui.main_window.MainWindow`, ``label`` =
:class:`~gui.labelling_view.LabellingView`); label actions only fire while the labelling view has focus, so the
arrow keys still move through the dataset grid elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass

from PySide6.QtCore import Qt
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import QWidget


@dataclass(frozen=True)
class ActionSpec:
    """One action: the method it calls (with ``args``), its text, shortcuts, tooltip, menu and scope."""

    name: str
    text: str
    shortcuts: tuple[str, ...] = ()
    tip: str = ""
    menu: str = ""
    scope: str = "window"
    method: str = ""  # defaults to name
    args: tuple = ()


ACTIONS: tuple[ActionSpec, ...] = (
    ActionSpec("new_dataset", "&New dataset…", ("Ctrl+N",), "Create an empty dataset folder", "&File"),
    ActionSpec("open_dataset_dialog", "&Open dataset…", ("Ctrl+O",), "Open a <person>/<expression> dataset folder", "&File"),
    ActionSpec("import_folder", "&Import labels…", ("Ctrl+I",), "Import a folder of labels: CK+-style trees, "
               "<person>_<expression> files, 300-W NAME.jpg + NAME.pts", "&File"),
    ActionSpec("import_file", "Import annotation &file…", ("Ctrl+Shift+I",), "Import a COCO keypoints, dlib imglab, "
               "labelme, LJSON, .pts or CSV file", "&File"),
    ActionSpec("export_pts", "Export .&pts…", (), "Export every complete cell as .pts", "&File", method="export", args=("pts",)),
    ActionSpec("export_ljson", "Export &LJSON…", (), "Export every labelled cell as LJSON", "&File", method="export", args=("ljson",)),
    ActionSpec("export_coco", "Export &COCO keypoints…", (), "Export one COCO keypoints JSON file", "&File", method="export", args=("coco",)),
    ActionSpec("quit", "&Quit", ("Ctrl+Q",), "Close Mien (everything is saved already)", "&File", method="close"),
    ActionSpec("undo", "&Undo", ("Ctrl+Z",), "Undo the last edit (on any image)", "&Edit"),
    ActionSpec("redo", "&Redo", ("Ctrl+Shift+Z", "Ctrl+Y"), "Redo", "&Edit"),
    ActionSpec("add_person", "Add &person…", ("Ctrl+P",), "Add a person (a row of the grid)", "&Dataset"),
    ActionSpec("add_photo", "Add p&hoto…", ("Ctrl+Shift+O",), "Add a photo to a person × expression cell", "&Dataset"),
    ActionSpec("train_models", "&Train models…", ("Ctrl+T",), "Build the ASM and expression models from this dataset", "&Dataset", method="train_models_dialog"),
    ActionSpec("next_image", "&Next image", ("Ctrl+PgDown",), "Label the next cell with a photo", "&Dataset"),
    ActionSpec("previous_image", "Pre&vious image", ("Ctrl+PgUp",), "Label the previous cell with a photo", "&Dataset"),
    ActionSpec("copy_expression", "&Copy expression from photo…", (), "Give the synthesis photo the expression "
               "another photo or landmark file shows (measured from its own neutral face)", "&Synthesis"),
    # Labelling (active while the labelling view has focus).
    ActionSpec("skip_point", "&Skip point", ("S",), "Leave the current point without a position and go on", "&Label", "label"),
    ActionSpec("toggle_occluded", "Mark &occluded", ("O",), "Occluded: the selected (or the next placed) point is hidden", "&Label", "label"),
    ActionSpec("delete_points", "&Delete points", ("Delete", "Backspace"), "Remove the selected points", "&Label", "label"),
    ActionSpec("accept_suggestions", "&Accept suggestions", ("Return", "Enter"), "Confirm the suggested (dashed) points", "&Label", "label"),
    ActionSpec("suggest_mirror", "&Mirror other side", ("M",), "Suggest the missing side from the placed one", "&Label", "label"),
    ActionSpec("suggest_derived", "Suggest de&rived", ("D",), "Suggest derived points (pupils, lids, lower brows)", "&Label", "label"),
    ActionSpec("auto_fit", "Auto-&fit (ASM)", ("Ctrl+F",), "Place all open points with the Active Shape Model", "&Label", "label"),
    ActionSpec("select_all", "Select &all", ("Ctrl+A",), "Select every positioned point", "&Label", "label"),
    ActionSpec("previous_point", "Previous point", ("[",), "Make the previous point the one to place", "&Label", "label", "step_current", (-1,)),
    ActionSpec("next_point", "Next point", ("]",), "Make the next point the one to place", "&Label", "label", "step_current", (1,)),
    ActionSpec("place_mode", "&Place mode", ("P",), "Clicks place the next point", "&Label", "label"),
    ActionSpec("edit_mode", "&Edit mode", ("E",), "Clicks select; drag a box to select several", "&Label", "label"),
    ActionSpec("toggle_labels", "Show point &numbers", ("L",), "Show or hide point numbers", "&View", "label"),
    ActionSpec("fit_to_window", "&Fit to window", ("F", "Ctrl+0"), "Show the whole photo", "&View", "label"),
    ActionSpec("fit_to_points", "&Zoom to landmarks", ("Z",), "Zoom onto the placed landmarks", "&View", "label"),
    ActionSpec("nudge_left", "Nudge left", ("Left",), "", "", "label", "nudge", ("left", False)),
    ActionSpec("nudge_right", "Nudge right", ("Right",), "", "", "label", "nudge", ("right", False)),
    ActionSpec("nudge_up", "Nudge up", ("Up",), "", "", "label", "nudge", ("up", False)),
    ActionSpec("nudge_down", "Nudge down", ("Down",), "", "", "label", "nudge", ("down", False)),
    ActionSpec("nudge_left_fast", "Nudge left 10 px", ("Shift+Left",), "", "", "label", "nudge", ("left", True)),
    ActionSpec("nudge_right_fast", "Nudge right 10 px", ("Shift+Right",), "", "", "label", "nudge", ("right", True)),
    ActionSpec("nudge_up_fast", "Nudge up 10 px", ("Shift+Up",), "", "", "label", "nudge", ("up", True)),
    ActionSpec("nudge_down_fast", "Nudge down 10 px", ("Shift+Down",), "", "", "label", "nudge", ("down", True)),
)


def build_actions(owners: dict[str, QWidget], specs: tuple[ActionSpec, ...] = ACTIONS) -> dict[str, QAction]:
    """Create one QAction per spec, owned by (and active in) ``owners[spec.scope]``, calling its method."""
    out = {}
    for spec in specs:
        owner = owners[spec.scope]
        action = QAction(spec.text, owner)
        action.setObjectName(spec.name)
        action.setShortcuts([QKeySequence(s) for s in spec.shortcuts])
        tip = spec.tip + (f" ({spec.shortcuts[0]})" if spec.shortcuts and spec.tip else "")
        action.setToolTip(tip)
        action.setStatusTip(spec.tip)
        if spec.scope != "window":
            action.setShortcutContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
        owner.addAction(action)
        method = getattr(owner, spec.method or spec.name)
        action.triggered.connect(lambda _checked=False, m=method, a=spec.args: m(*a))
        out[spec.name] = action
    return out


def menus() -> list[tuple[str, list[str]]]:
    """Menu titles and their action names, in table order (actions without a menu are shortcuts only)."""
    out: dict[str, list[str]] = {}
    for spec in ACTIONS:
        if spec.menu:
            out.setdefault(spec.menu, []).append(spec.name)
    return list(out.items())
