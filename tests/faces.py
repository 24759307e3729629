"""Plausible test faces: the bundled Einstein landmarks (68 iBUG points), jittered, for tests that need many shapes.

Landmark files are checked against their scheme's layout when read (left/right, above/below), so uniformly random
points are no longer a shape a dataset accepts.
"""

from __future__ import annotations

import numpy as np

import resources
from engine.shapes_io import read_landmarks

EINSTEIN68 = read_landmarks(resources.path("samples", "einstein.pts"))


def face68(rng: np.random.Generator, jitter: float = 1.5, scale: float = 1.0) -> np.ndarray:
    """A (68, 2) face: Einstein's points scaled about their centre, each moved by Gaussian noise of ``jitter`` px."""
    c = EINSTEIN68.mean(axis=0)
    return c + scale * (EINSTEIN68 - c) + rng.normal(scale=jitter, size=EINSTEIN68.shape)
