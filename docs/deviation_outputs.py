"""Deviations of synthesis outputs between two versions of the code, for changes that are *not* bit-identical.

:mod:`hash_outputs` says whether the 252 outputs are the same; this keeps the outputs themselves (the images, applied
targets, box maps and fold decisions of the same cases) so that a change meant to alter their values within a
tolerance can be measured against the exact output::

    .venv/bin/python docs/deviation_outputs.py before/     # on the old commit (one .npz per case)
    .venv/bin/python docs/deviation_outputs.py after/      # on the new one
    .venv/bin/python docs/deviation_outputs.py --compare before/ after/

The comparison prints the largest and mean grey-level deviation of the images, the largest map deviation (px), the
largest applied-target deviation and how many fold-over or damping decisions changed, then the worst cases.
``--quick`` leaves the exact renders out. The engine is imported first (its single-threaded BLAS), as in
:mod:`hash_outputs`.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import engine  # noqa: E402,F401  (first: OPENBLAS_NUM_THREADS=1 before numpy loads)

import json  # noqa: E402

import numpy as np  # noqa: E402

import hash_outputs  # noqa: E402


def dump(out_dir: Path, quick: bool = False) -> int:
    """Write every case of :func:`hash_outputs.hashes` to ``out_dir`` (one ``NNN.npz`` each); the number written."""
    from engine.benchmarks.warp import face_scene
    from engine.shapes.scheme import load_scheme
    from engine.warping.face_parts import FaceParts
    from engine.warping.face_warp import FaceWarper
    from engine.warping.synthesis import SynthesisSession, View

    out_dir.mkdir(parents=True, exist_ok=True)
    n = 0

    def save(key: str, image: np.ndarray, target: np.ndarray, warp) -> None:
        nonlocal n
        np.savez(out_dir / f"{n:03d}.npz", key=key, image=image, target=target, box_map=warp.box_map,
                 decision=np.array([float(warp.foldover), float(warp.min_jacobian), float(warp.damping)]))
        n += 1

    for name, image, shape in hash_outputs.faces(out_dir.parent / "biden_fit.npy"):
        h, w = image.shape[:2]
        views = (None, View((0, 0, w, h), 1.0), View((w // 5, h // 6, 4 * w // 5, 5 * h // 6), 0.45))
        for detail in (0.0, 1.0):
            session = SynthesisSession(image, shape, detail=detail)
            for k, blend in enumerate(hash_outputs.BLENDS):
                key = f"{name}|d{detail}|{json.dumps(blend, sort_keys=True)}"
                for i, view in enumerate(views):
                    r = session.render(blend, exact=False, view=view)
                    save(f"{key}|fast|v{i}", r.image, r.target_shape, r.warp)
                if not quick and (name in ("einstein", "biden") or k < 2):
                    r = session.render(blend, exact=True)
                    save(f"{key}|exact", r.image, r.target_shape, r.warp)
    image, source, target = face_scene(866, 1155)
    warper = FaceWarper(image, source, FaceParts.from_scheme(load_scheme("face78")))
    for exact in ((False,) if quick else (False, True)):
        r = warper.warp(target, exact=exact)
        save(f"benchwarp|{'exact' if exact else 'fast'}", r.image, target, r)
    return n


def compare(a: Path, b: Path, worst: int = 8) -> list[str]:
    """Report lines on the deviations of the cases in ``b`` from those in ``a``."""
    rows = []
    for fa in sorted(a.glob("[0-9][0-9][0-9].npz")):
        if not (b / fa.name).exists():
            continue
        x, y = np.load(fa), np.load(b / fa.name)
        if str(x["key"]) != str(y["key"]):
            return [f"{fa.name}: different cases ({x['key']} / {y['key']})"]
        grey = np.abs(x["image"].astype(np.int16) - y["image"].astype(np.int16))
        same_map = x["box_map"].shape == y["box_map"].shape
        px = float(np.abs(x["box_map"] - y["box_map"]).max()) if same_map and x["box_map"].size else 0.0
        rows.append((str(x["key"]), int(grey.max()), float(grey.mean()), int((grey > 0).sum()), px,
                     float(np.abs(x["target"] - y["target"]).max()), x["decision"], y["decision"]))
    if not rows:
        return ["no common cases"]
    out = [f"{len(rows)} cases, {sum(r[1] == 0 for r in rows)} identical images; grey levels: max "
           f"{max(r[1] for r in rows)}, mean {np.mean([r[2] for r in rows]):.2e} (worst case's mean "
           f"{max(r[2] for r in rows):.2e}); map: max {max(r[4] for r in rows):.3g} px; applied target: max "
           f"{max(r[5] for r in rows):.3g} px",
           f"fold-over decisions changed: {sum(r[6][0] != r[7][0] for r in rows)}, dampings changed: "
           f"{sum(r[6][2] != r[7][2] for r in rows)}"]
    for r in sorted(rows, key=lambda r: (-r[1], -r[4]))[:worst]:
        out.append(f"  {r[0]}: grey max {r[1]}, mean {r[2]:.2e}, {r[3]} values changed; map {r[4]:.3g} px")
    return out


def main(argv: list[str]) -> int:
    if argv[:1] == ["--compare"] and len(argv) == 3:
        print("\n".join(compare(Path(argv[1]), Path(argv[2]))))
        return 0
    args = [a for a in argv if a != "--quick"]
    if len(args) != 1 or args[0].startswith("-"):  # "--help", or an option taken for the output folder
        print(__doc__)
        return 2
    print(f"{dump(Path(args[0]), quick='--quick' in argv)} cases written to {args[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
