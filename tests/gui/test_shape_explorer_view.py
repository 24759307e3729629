"""The shape-model explorer: PDM mode sliders morph the mean shape."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from engine.shapes.pdm import PointDistributionModel
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import load_shape
from gui.shape_explorer_view import TICKS_PER_SIGMA, ShapeExplorerView

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def pdm(rng):
    scheme = load_scheme("face78")
    base, _ = load_shape(ROOT / "resources/samples/einstein.pts", scheme)
    # Faces that vary along two smooth directions (mouth opening, face width), plus pose and noise.
    mouth = np.zeros_like(base)
    mouth[list(scheme.groups["outer_lip"]) + list(scheme.groups["inner_lip"]), 1] = 1.0
    width = np.zeros_like(base)
    width[:, 0] = base[:, 0] - base[:, 0].mean()
    shapes = []
    for _ in range(40):
        s = base + rng.normal(0, 6) * mouth + rng.normal(0, 0.05) * width + rng.normal(0, 0.3, base.shape)
        a = rng.normal(0, 0.1)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        shapes.append(s @ rot.T * rng.uniform(0.8, 1.2) + rng.normal(0, 20, 2))
    return PointDistributionModel.from_shapes(np.array(shapes), scheme="face78"), scheme


def test_sliders_morph_the_mean_by_exactly_the_chosen_sigmas(qtbot, pdm, tmp_path):
    model, scheme = pdm
    view = ShapeExplorerView(model, scheme, n_modes=4)
    qtbot.addWidget(view)
    view.resize(700, 420)
    assert len(view.sliders) == min(4, model.n_modes)
    assert np.allclose(view.shape(), model.mean)
    shown = []
    view.shapeChanged.connect(shown.append)
    view.sliders[0].setValue(2 * TICKS_PER_SIGMA)  # +2σ on mode 1
    view.sliders[1].setValue(-3 * TICKS_PER_SIGMA)  # −3σ on mode 2 (the limit)
    view.sliders[1].setValue(-99 * TICKS_PER_SIGMA)  # beyond the limit: the slider clamps to ±3σ
    assert view.sliders[1].value() == -3 * TICKS_PER_SIGMA
    # Orthonormal modes: projecting the drawn shape gives back the slider settings in units of √λ.
    b = model.project(shown[-1])
    sig = np.sqrt(model.eigenvalues)
    assert b[0] / sig[0] == pytest.approx(2.0) and b[1] / sig[1] == pytest.approx(-3.0)
    assert np.allclose(b[2:], 0, atol=1e-12)
    assert np.linalg.norm(shown[-1] - model.mean) == pytest.approx(np.hypot(2 * sig[0], 3 * sig[1]))
    view.show()
    view.grab().save(str(tmp_path / "explorer.png"))
    view.reset()
    assert np.allclose(view.shape(), model.mean) and all(s.value() == 0 for s in view.sliders)


def test_first_mode_of_a_mouth_varying_set_moves_the_mouth(qtbot, pdm):
    model, scheme = pdm
    view = ShapeExplorerView(model, scheme)
    qtbot.addWidget(view)
    view.sliders[0].setValue(3 * TICKS_PER_SIGMA)
    moved = np.linalg.norm(view.shape() - model.mean, axis=1)
    lips = list(scheme.groups["outer_lip"]) + list(scheme.groups["inner_lip"])
    others = [i for i in range(scheme.n_points) if i not in lips]
    assert moved[lips].mean() > 2 * moved[others].mean()  # GPA spreads a little of it over the face
