"""The labelling benchmark runs end to end and reports what it measured (no timing asserted)."""

import argparse

from gui import bench_labelling


def test_bench_labelling_places_every_click(qtbot, tmp_path):
    p = argparse.ArgumentParser()
    bench_labelling.add_arguments(p)
    out = bench_labelling.run(p.parse_args(["--ckplus", str(tmp_path / "absent"), "--repeat", "5"]))
    assert out["placed"] == 5  # every timed click placed a point
    assert out["grid_cells"] == 13
    assert {"click_to_placed_ms", "autosave_flush_ms", "grid_refresh_ms"} <= set(out)
