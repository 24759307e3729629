"""``mien bench warp``'s timing beside the machine's floor of the same moments."""

from __future__ import annotations

import time

import pytest

from engine.benchmarks.warp import machine, time_beside_floor


def test_time_beside_floor_reports_the_ratio_to_the_interleaved_floor():
    out: dict = {}
    calls = []

    def work():
        calls.append(time.perf_counter())
        time.sleep(0.004)

    time_beside_floor(out, "work", work, 5, "work_floor_ms")
    assert len(calls) == 5
    assert out["work_ms"] >= 4.0 and out["work_best_ms"] <= out["work_ms"]  # at least the sleep
    assert out["work_floor_ms"] > 0
    assert out["work_floors"] == pytest.approx(out["work_ms"] / out["work_floor_ms"])


def test_machine_names_the_load_and_the_blas_threads():
    """The engine runs its small solves single-threaded unless the environment says otherwise, and the bench says
    which (checked in fresh interpreters, so whatever this process's environment holds does not matter)."""
    import json
    import os
    import subprocess
    import sys

    m = machine()
    assert m["load_average_1min"] >= 0 and m["cpus"] >= 1
    code = "import json, engine.benchmarks.warp as w; print(json.dumps(w.machine()))"
    for given, expected in ((None, "1"), ("3", "3")):
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
        if given is not None:
            env["OPENBLAS_NUM_THREADS"] = given
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        assert json.loads(out.stdout)["blas_threads"] == expected, (given, out.stdout)
