"""engine.workflows.tracking: a face followed through a video, each frame started from the previous frame's face."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import resources
from engine.fitting.asm import load_default_asm
from engine.fitting.asm_fitting import AsmFitter
from engine.errors import FitError
from engine.expressions.expression import load_default_expression_model
from engine.shapes.scheme import load_scheme
from engine.warping.synthesis import SynthesisSession
from engine.workflows.tracking import track_faces


@pytest.fixture(scope="module")
def clip():
    """Biden's photo (half size) going to surprise while the head drifts 6 px a frame, then a cut to the same face
    80 px further left (frame 4): frames and the landmarks each frame truly shows (the warp's applied shape)."""
    image = cv2.resize(cv2.imread(str(resources.path("samples", "biden.jpg"))), None, fx=0.5, fy=0.5,
                       interpolation=cv2.INTER_AREA)
    fitter = AsmFitter(load_default_asm())
    shape = fitter.fit(image).shape
    session = SynthesisSession(image, shape, load_default_expression_model(), source="neutral")
    frames, truth = [], []
    for k, (s, dx) in enumerate([(0.0, 0), (0.3, 6), (0.6, 12), (0.9, 18), (1.0, -62), (0.7, -56)]):
        r = session.render({"surprise": s}, exact=False)
        m = np.float32([[1, 0, dx], [0, 1, dx / 2]])
        frames.append(cv2.warpAffine(r.image, m, image.shape[1::-1], borderMode=cv2.BORDER_REPLICATE))
        truth.append(np.asarray(r.target_shape) + [dx, dx / 2])
    return fitter, frames, truth


def test_a_drifting_face_is_followed_and_a_cut_is_found_again(clip):
    fitter, frames, truth = clip
    scheme = load_scheme(fitter.model.scheme)
    tracked = list(track_faces(frames, fitter))
    assert [t.index for t in tracked] == list(range(len(frames)))
    eye = np.linalg.norm(truth[0][scheme.normalisation[0]] - truth[0][scheme.normalisation[1]])
    nme = [np.linalg.norm(t.shape - s, axis=1).mean() / eye for t, s in zip(tracked, truth)]
    assert max(nme) < 0.045, np.round(nme, 3)  # every frame on the face (measured ≤ 2.9 %; last-stage refines
    # from the previous shape drifted to 7 % by frame 1 and lost the face at the cut: 90 %)
    assert [t.start for t in tracked[:4]] == ["detector", "previous", "previous", "previous"]
    assert tracked[4].start == "detector"  # 80 px off the previous face: asked the detector again
    assert tracked[5].start == "previous"


def test_a_frame_without_a_face_is_named(clip):
    fitter, frames, _ = clip
    with pytest.raises(FitError, match="frame 0"):
        list(track_faces([np.full_like(frames[0], 90)], fitter))
