"""``mien gui --screenshot OUT.png --inspect PHOTO``: the fit inspector (and the shape-model tab) offscreen."""

from __future__ import annotations

import numpy as np

import resources
from engine.cli import main
from engine.files.imageio import read_image
from tests.gui.test_inspector_view import asm  # noqa: F401  (fixture)


def test_inspect_screenshot_with_a_box_and_the_explorer(qapp, tmp_path, asm):  # noqa: F811
    model = tmp_path / "asm.npz"
    asm.save(model)
    out = tmp_path / "inspect.png"
    assert main(["gui", "--screenshot", str(out), "--size", "1000x640", "--asm", str(model), "--inspect",
                 str(resources.path("samples", "einstein.jpg")), "--box", "345,270,100,110"]) == 0
    img = read_image(out)
    assert img.shape[:2] == (640, 1000)
    # quality-coloured points: saturated green and red pixels appear over the (grey) photo
    b, g, r = (img[..., k].astype(int) for k in range(3))
    assert ((g - r > 80) & (g - b > 80)).sum() > 20 and ((r - g > 80) & (r - b > 80)).sum() > 20
    out2 = tmp_path / "explorer.png"
    assert main(["gui", "--screenshot", str(out2), "--size", "1000x640", "--asm", str(model), "--view",
                 "Shape model"]) == 0
    assert np.abs(read_image(out2).astype(int) - img).mean() > 5


def test_synthesise_with_this_fit_opens_it_in_the_synthesis_view(qapp, qtbot, tmp_path, asm):  # noqa: F811
    import argparse

    from gui.cli import add_arguments, build_window

    model = tmp_path / "asm.npz"
    asm.save(model)
    p = argparse.ArgumentParser()
    add_arguments(p)
    window = build_window(p.parse_args(["--asm", str(model), "--inspect",
                                        str(resources.path("samples", "einstein.jpg")), "--box", "340,262,110,125"]))
    qtbot.addWidget(window)
    inspector, synth = window.view("Inspector"), window.view("Synthesis")
    inspector.synth_button.click()
    assert window.current_view_name() == "Synthesis"
    assert np.array_equal(synth.shape, inspector.shape) and synth.image is inspector.image
    synth.set_strengths({"happy": 0.5})
    result = synth.wait_for_preview().result  # the part of this photo the canvas shows, at its resolution
    assert result.view == synth.preview_view() and np.array_equal(result.source_shape, inspector.shape)
    if result.view is None:
        assert result.image.shape == inspector.image.shape
    window.close()
