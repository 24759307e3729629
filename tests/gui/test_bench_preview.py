"""``mien bench preview``: runs the GUI's preview path offscreen and reports the agreed keys."""

from __future__ import annotations

import json

import pytest

from gui import bench_preview
from tests.gui.test_synthesis_view import expression_model  # noqa: F401  (fixture)


@pytest.fixture(autouse=True)
def short_drag(monkeypatch):
    monkeypatch.setattr(bench_preview, "DRAG_SECONDS", 0.25)


def test_measure_times_real_slider_moves_and_reports_stages(qtbot, expression_model):  # noqa: F811
    out = bench_preview.measure(256, n_frames=5, model=expression_model)
    assert set(out) == ({f"{k}_ms_1mp" for k in ("median", "p95", "target", "render", "warp", "qimage")}
                        | {"pixels_1mp", "drag_frames_per_s_1mp", "drag_gui_stall_ms_1mp", "drag_moves_1mp",
                           "view_pixels_1mp", "view_scale_1mp", "floor_ms_1mp", "median_floors_1mp",
                           "render_floors_1mp"})
    assert abs(out["pixels_1mp"] - 256 * 256) < 600
    assert 0 < out["view_pixels_1mp"] <= out["pixels_1mp"] and 0 < out["view_scale_1mp"] <= 1  # what is shown
    assert 0 < out["median_ms_1mp"] <= out["p95_ms_1mp"]
    assert out["render_ms_1mp"] >= out["target_ms_1mp"] > 0
    # the floor of the same moments beside the medians, and the ratio to it
    assert out["floor_ms_1mp"] > 0 and out["median_floors_1mp"] == pytest.approx(out["median_ms_1mp"] / out["floor_ms_1mp"])
    # The drag ran on real slider moves; how many fit in its 0.25 s, and how many frames came back, is the
    # benchmark's figure, not this test's (it depends on the machine's load: 6 and 7 moves at load 11-14).
    assert out["drag_moves_1mp"] >= 1 and out["drag_frames_per_s_1mp"] >= 0 and out["drag_gui_stall_ms_1mp"] >= 0


def test_cli_json_keys(qtbot, expression_model, tmp_path, capsys, monkeypatch):  # noqa: F811
    from engine.cli import main

    path = tmp_path / "model.npz"
    expression_model.save(path)
    monkeypatch.setattr(bench_preview, "DEFAULT_SIZES", (128, 192))  # small stand-ins for 1 MP / 4 MP
    monkeypatch.setattr(bench_preview, "_label", lambda size: {128: "1mp", 192: "4mp"}[size])
    assert main(["bench", "preview", "--frames", "5", "--model", str(path), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["remap_1mp_floor_ms"] > 0 and "load_average_1min" in res  # the machine's floor, beside the timings
    assert "load_average_1min_end" in res and res["blas_threads"] == "1"  # what the timings depended on
    for key in ("median_ms_1mp", "p95_ms_1mp", "median_ms_4mp", "p95_ms_4mp"):
        assert res[key] > 0


def test_bad_options_are_clear_errors(capsys):
    from engine.cli import main

    assert main(["bench", "preview", "--size", "10"]) == 2
    assert "64 … 8192" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["bench", "preview", "--size", "big"])
