"""Plausible test faces: the bundled Einstein landmarks (68 iBUG points), jittered, for tests that need many shapes.

Landmark files are checked against their scheme's layout when read (left/right, above/below), so uniformly random
points are no longer a shape a dataset accepts.
"""

from __future__ import annotations

import numpy as np

import resources
from engine.shapes.shapes_io import read_landmarks

EINSTEIN68 = read_landmarks(resources.path("samples", "einstein.pts"))


def face68(rng: np.random.Generator, jitter: float = 1.5, scale: float = 1.0) -> np.ndarray:
    """A (68, 2) face: Einstein's points scaled about their centre, each moved by Gaussian noise of ``jitter`` px."""
    c = EINSTEIN68.mean(axis=0)
    return c + scale * (EINSTEIN68 - c) + rng.normal(scale=jitter, size=EINSTEIN68.shape)


#: AR22: face22's 22 points in an order of their own (new point j is face22's point AR22_ORDER[j]), as a user's
#: AR-face-style markup would come. Same names, so the layout check knows where each belongs.
AR22_ORDER = [15, 3, 8, 20, 0, 12, 17, 5, 10, 19, 1, 14, 7, 21, 2, 9, 16, 4, 11, 13, 6, 18]
#: Its three expressions (the AR face database's neutral, smile and anger).
AR22_EXPRESSIONS = ("neutral", "happy-extreme", "angry-extreme")


def ar22_scheme_dict() -> dict:
    """The AR22 scheme's JSON: face22 renumbered by :data:`AR22_ORDER` (groups, contours, mirror, derivation)."""
    from engine.shapes.scheme import load_scheme

    src = load_scheme("face22").to_dict()
    inv = {old: new for new, old in enumerate(AR22_ORDER)}
    rules = {r["index"]: r for r in src["derivations"]["ibug68"]["rules"]}
    return {**src, "name": "ar22", "description": "face22's points in an order of their own (a test scheme)",
            "names": [src["names"][o] for o in AR22_ORDER],
            "groups": {k: sorted(inv[i] for i in v) for k, v in src["groups"].items()},
            "contours": [{**c, "indices": [inv[i] for i in c["indices"]]} for c in src["contours"]],
            "mirror": [inv[src["mirror"][o]] for o in AR22_ORDER],
            "normalisation": [inv[i] for i in src["normalisation"]],
            "stable": sorted(inv[i] for i in src["stable"]),
            "derivations": {"ibug68": {"n_source": 68, "derived": [],
                                       "rules": [{**rules[o], "index": j} for j, o in enumerate(AR22_ORDER)]}}}


def write_ar22_dataset(ckplus, root) -> int:
    """A 22-point, three-expression data set in AR22's own order from CK+ shapes, in ``root`` (never the repo):
    every CK+ person with a neutral shape and a smile or anger; half the people as 22-point files, the other half
    as their 68-point CK+ files (derived on reading: a data set may mix schemes). ``dataset.json`` names the
    scheme file beside it. Returns the number of people."""
    import json
    import shutil
    from pathlib import Path

    from engine.shapes.scheme import LandmarkScheme, load_scheme
    from engine.shapes.shapes_io import write_landmarks

    root, ckplus = Path(root), Path(ckplus)
    scheme = LandmarkScheme.from_dict(ar22_scheme_dict())
    root.mkdir(parents=True, exist_ok=True)
    (root / "ar22.json").write_text(json.dumps(scheme.to_dict(), indent=1))
    (root / "dataset.json").write_text(json.dumps({"format": "mien-dataset", "scheme": "ar22.json"}))
    people = [p for p in sorted(ckplus.iterdir()) if (p / "neutral.pts").exists()
              and any((p / f"{e}.pts").exists() for e in AR22_EXPRESSIONS[1:])]
    for k, person in enumerate(people):
        for e in AR22_EXPRESSIONS:
            src = person / f"{e}.pts"
            if not src.exists():
                continue
            dst = root / person.name / f"{e}.pts"
            dst.parent.mkdir(exist_ok=True)
            if k % 2:
                shutil.copyfile(src, dst)
            else:
                write_landmarks(dst, scheme.derive_from(read_landmarks(src), "ibug68")[0])
    return len(people)
