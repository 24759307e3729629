"""Mien's ``.pts`` and LJSON v3, read by menpo's own importer (``menpo.io.import_landmark_file``): the same points
(menpo holds them as (y, x), 0-based: it subtracts 1 from ``.pts``), LJSON's group, labels and edges as the scheme
has them; and menpo's files read back by Mien."""

from __future__ import annotations

import numpy as np

from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import read_landmarks, write_landmarks
from tests.faces import face68
from tests.interop.clients import client


def test_menpo_reads_mien_pts_and_ljson_as_mien_does(tmp_path, rng):
    mio = client("menpo.io", "menpo")
    scheme = load_scheme("ibug68")
    truth = face68(rng)
    write_landmarks(tmp_path / "a.pts", truth)
    write_landmarks(tmp_path / "a.ljson", truth, scheme)

    (pts,) = mio.import_landmark_file(str(tmp_path / "a.pts")).values()
    np.testing.assert_allclose(pts.points[:, ::-1], truth, atol=5.1e-5)  # (y, x) → (x, y); .pts keeps 4 decimals

    groups = mio.import_landmark_file(str(tmp_path / "a.ljson"))
    assert list(groups) == ["ibug68"]
    graph = groups["ibug68"]
    np.testing.assert_allclose(graph.points[:, ::-1], truth, atol=1e-9)
    assert list(graph.labels) == list(scheme.groups)
    for label, members in scheme.groups.items():
        np.testing.assert_allclose(graph.get_label(label).points[:, ::-1], truth[list(members)], atol=1e-9)
    edges = {tuple(sorted(e)) for e in graph.edges.tolist()}
    assert edges == {tuple(sorted(e)) for e in scheme.edges()}


def test_mien_reads_what_menpo_writes(tmp_path, rng):
    client("menpo.io", "menpo")
    import menpo.io as mio
    from menpo.shape import PointCloud

    truth = face68(rng)
    cloud = PointCloud(truth[:, ::-1].copy())
    mio.export_landmark_file(cloud, str(tmp_path / "m.pts"))
    mio.export_landmark_file(cloud, str(tmp_path / "m.ljson"))
    np.testing.assert_allclose(read_landmarks(tmp_path / "m.pts"), truth, atol=1e-3)
    np.testing.assert_allclose(read_landmarks(tmp_path / "m.ljson"), truth, atol=1e-9)
