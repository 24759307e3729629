"""dlib imglab XML that ``mien convert`` writes, used by dlib itself: ``train_shape_predictor`` and
``test_shape_predictor`` on an XML written into another folder than the photos (dlib opens the photos relative to
the XML), and the trained predictor's ``part(i)`` in iBUG order (dlib numbers parts in the sorted order of their
names, so Mien names them ``00`` … ``67``). dlib comes as the prebuilt ``dlib-bin`` wheel (no compiling)."""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET

import numpy as np

from engine.cli import main
from engine.shapes.shapes_io import read_landmarks
from tests.interop.clients import client

N_FACES = 12


def test_a_predictor_trained_on_mien_xml_returns_parts_in_ibug_order(helen_train, tmp_path, capsys):
    dlib = client("dlib", "dlib-bin")
    photos = tmp_path / "photos"
    photos.mkdir()
    pts_files = sorted(helen_train.glob("*.pts"))[:N_FACES]
    truth = {}
    for f in pts_files:
        shutil.copy(f, photos / f.name)
        shutil.copy(f.with_suffix(".jpg"), photos / f.with_suffix(".jpg").name)
        truth[f.stem] = read_landmarks(f)
    xml = tmp_path / "dlib" / "train.xml"
    assert main(["convert", str(photos), str(xml)]) == 0, capsys.readouterr().err
    doc = ET.parse(xml).getroot()
    images = doc.find("images").findall("image")
    assert all(im.get("file").startswith("../photos/") for im in images)  # relative to the XML, not bare names

    options = dlib.shape_predictor_training_options()
    options.oversampling_amount = 4
    options.cascade_depth = 6
    options.num_trees_per_cascade_level = 60
    options.tree_depth = 3
    options.nu = 0.2
    options.random_seed = "mien"
    options.num_threads = 1
    model = tmp_path / "dlib" / "predictor.dat"
    dlib.train_shape_predictor(str(xml), str(model), options)  # dlib opens every photo: 'Unable to open' before
    err = dlib.test_shape_predictor(str(xml), str(model))
    # mean error in px over the XML's own faces: 0 here, as the predictor learns the whole-pixel parts it is given
    assert 0 <= err < 10, err

    predictor = dlib.shape_predictor(str(model))
    mine, permuted = [], []
    string_order = sorted(range(68), key=str)  # how dlib would number parts named 0 … 67: 0, 1, 10, 11 …
    for im in images:
        photo = dlib.load_rgb_image(str(xml.parent / im.get("file")))
        box = im.find("box")
        rect = dlib.rectangle(int(box.get("left")), int(box.get("top")),
                              int(box.get("left")) + int(box.get("width")) - 1,
                              int(box.get("top")) + int(box.get("height")) - 1)
        shape = predictor(photo, rect)
        got = np.array([[shape.part(i).x, shape.part(i).y] for i in range(shape.num_parts)], float)
        want = truth[im.get("file").rsplit("/", 1)[-1].rsplit(".", 1)[0]]
        assert got.shape == (68, 2)
        mine.append(np.linalg.norm(got - want, axis=1).mean())
        permuted.append(np.linalg.norm(got - want[string_order], axis=1).mean())
    # read as iBUG order, part(i) is point i: the training error, far below the error of the string order
    assert np.mean(mine) < 10 and np.mean(mine) < 0.3 * np.mean(permuted), (np.mean(mine), np.mean(permuted))
