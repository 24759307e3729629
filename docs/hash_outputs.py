"""Hashes of synthesis outputs, to show that a restructuring leaves every pixel as it was.

Run it on the code before and after a change, then compare::

    .venv/bin/python docs/hash_outputs.py before.json     # on the old commit
    .venv/bin/python docs/hash_outputs.py after.json      # on the new one
    .venv/bin/python docs/hash_outputs.py --compare before.json after.json

It renders Einstein (bundled), Biden (its ASM fit, kept in ``biden_fit.npy`` beside the first output so both runs use
the same landmarks) and three helen-test faces from ``../shared`` (or ``$MIEN_SHARED``) at seven blends (happy 1,
surprise 1.5, sad 1, angry 1.2, happy 0.4 + surprise 0.5, disgust 1, fear 1.5) with the skin detail off and on:
the fast path over the whole photo, a 1:1 view and a 0.45 zoomed-out view, the exact path on Einstein and Biden
(all blends) and the helen faces (the first two); and the ``mien bench warp`` scene's fast and exact maps. Each
entry hashes the image and the applied target. ``--quick`` leaves the exact renders out.

The engine is imported before numpy, so its single-threaded BLAS holds: multi-threaded OpenBLAS rounds the spline
solves differently and changes about a third of the hashes in their last bits.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import engine  # noqa: E402,F401  (first: OPENBLAS_NUM_THREADS=1 before numpy loads)

import hashlib  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("MIEN_SHARED", ROOT.parent / "shared"))
HELEN = ("296814969_3", "2968560214_1", "296961468_1")
BLENDS = ({"happy": 1.0}, {"surprise": 1.5}, {"sad": 1.0}, {"angry": 1.2}, {"happy": 0.4, "surprise": 0.5},
          {"disgust": 1.0}, {"fear": 1.5})


def _hash(a: np.ndarray) -> str:
    return hashlib.sha1(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]


def faces(cache: Path) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, photo, face78 shape) of the faces hashed."""
    from engine.files.imageio import read_image
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape

    scheme = load_scheme("face78")
    samples = ROOT / "resources" / "samples"
    out = [("einstein", read_image(samples / "einstein.jpg"), load_shape(samples / "einstein.pts", scheme)[0])]
    biden = read_image(samples / "biden.jpg")
    if not cache.exists():
        from engine.fitting.asm_fitting import fit_face

        np.save(cache, fit_face(biden).shape)
    out.append(("biden", biden, np.load(cache)))
    for name in HELEN:
        jpg = SHARED / "data" / "faces" / "helen-test" / f"{name}.jpg"
        if jpg.exists():
            out.append((name, read_image(jpg), load_shape(jpg.with_suffix(".pts"), scheme)[0]))
    return out


def hashes(cache: Path, quick: bool = False) -> dict[str, str]:
    """Every output's hash, by a key naming the face, detail, blend and path."""
    from engine.benchmarks.warp import face_scene
    from engine.shapes.scheme import load_scheme
    from engine.warping.face_parts import FaceParts
    from engine.warping.face_warp import FaceWarper
    from engine.warping.synthesis import SynthesisSession, View

    out = {}
    for name, image, shape in faces(cache):
        h, w = image.shape[:2]
        views = (None, View((0, 0, w, h), 1.0), View((w // 5, h // 6, 4 * w // 5, 5 * h // 6), 0.45))
        for detail in (0.0, 1.0):
            session = SynthesisSession(image, shape, detail=detail)
            for k, blend in enumerate(BLENDS):
                key = f"{name}|d{detail}|{json.dumps(blend, sort_keys=True)}"
                for i, view in enumerate(views):
                    r = session.render(blend, exact=False, view=view)
                    out[f"{key}|fast|v{i}"] = f"{_hash(r.image)} {_hash(np.round(r.target_shape, 9))}"
                if not quick and (name in ("einstein", "biden") or k < 2):
                    r = session.render(blend, exact=True)
                    out[f"{key}|exact"] = f"{_hash(r.image)} {_hash(np.round(r.target_shape, 9))}"
    image, source, target = face_scene(866, 1155)
    warper = FaceWarper(image, source, FaceParts.from_scheme(load_scheme("face78")))
    for exact in ((False,) if quick else (False, True)):
        r = warper.warp(target, exact=exact)
        out[f"benchwarp|{'exact' if exact else 'fast'}"] = f"{_hash(r.image)} {_hash(r.box_map)}"
    return out


def main(argv: list[str]) -> int:
    if argv[:1] == ["--compare"] and len(argv) == 3:
        a, b = (json.loads(Path(p).read_text()) for p in argv[1:])
        common = [k for k in b if k in a]
        differ = [k for k in common if a[k] != b[k]]
        print(f"{len(common) - len(differ)} of {len(common)} compared outputs identical")
        for k in differ:
            print("  differs:", k)
        return 1 if differ else 0
    args = [a for a in argv if a != "--quick"]
    if len(args) != 1:
        print(__doc__)
        return 2
    path = Path(args[0])
    out = hashes(path.with_name("biden_fit.npy"), quick="--quick" in argv)
    path.write_text(json.dumps(out, indent=0, sort_keys=True))
    print(f"{len(out)} hashes written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
