"""A demo dataset built from the bundled samples, for trying the GUI and for the README screenshots.

``einstein`` gets all 13 expressions, synthesised from the sample photo by the engine, in every labelling state
(partly labelled with mirror suggestions, labelled, derived points unconfirmed, unlabelled); ``astronaut`` has a
neutral photo; ``new-person`` has no photo yet.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import resources
from engine.constants import EXPRESSIONS, NEUTRAL
from engine.files.imageio import read_image, write_image
from engine.progress import ProgressCallback
from engine.shapes.shapes_io import read_landmarks, write_landmarks
from engine.fitting.suggestions import mirror_suggestions
from gui.workspace import Workspace

#: Einstein's labelling progress on the neutral photo of the demo: the jaw, brows, nose and right eye.
DEMO_PLACED = tuple(range(0, 41))


def build_demo(root: str | Path, progress: ProgressCallback | None = None) -> Workspace:
    """Create the demo dataset in ``root`` (an empty or missing folder) and return it opened; ``progress(done,
    total, message)`` per photo (it runs off the GUI thread)."""
    from engine.warping.synthesis import SynthesisSession

    root = Path(root)
    ws = Workspace.open(root, create=True)
    photo = read_image(resources.path("samples", "einstein.jpg"))
    shape = ws.scheme.coerce(read_landmarks(resources.path("samples", "einstein.pts")))[0]
    ws.add_image("einstein", NEUTRAL, resources.path("samples", "einstein.jpg"))
    targets = {}
    # One session for the twelve photos (the warp's set-up is shared); the fast warp path is within 0.02 px of the
    # exact one inside the face, far below what a 90 % JPEG keeps, and 4–5× quicker.
    session = SynthesisSession(photo, shape)
    n = len(EXPRESSIONS) - 1
    for k, expr in enumerate(EXPRESSIONS[1:]):
        if progress is not None:
            progress(k, n, f"synthesising einstein/{expr}")
        base, intensity = expr.split("-")
        result = session.render({base: 0.5 if intensity == "moderate" else 1.0}, exact=False)
        write_image(root / "einstein" / f"{expr}.jpg", result.image, quality=90)
        targets[expr] = result.target_shape
    ws.add_image("astronaut", NEUTRAL, resources.path("samples", "astronaut.png"))
    ws.add_person("new-person")
    write_landmarks(root / "einstein" / "happy-extreme.pts", targets["happy-extreme"])
    write_landmarks(root / "einstein" / "surprise-moderate.pts", targets["surprise-moderate"][:68])
    ws.refresh()
    doc = ws.document("einstein", NEUTRAL)
    for i in DEMO_PLACED:
        doc.place(i, tuple(shape[i]))
    doc.suggest(mirror_suggestions(ws.scheme, np.array(doc.points)), "mirror")
    ws.record("einstein", NEUTRAL)
    ws.flush()
    if progress is not None:
        progress(n, n, "done")
    return ws
