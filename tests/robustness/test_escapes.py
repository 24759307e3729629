"""Data that points out of its folder is never read (issue 23: 3, 4, 19): a dataset.json ``scheme`` that is not a
bundled one's name names a file inside the dataset whatever its extension, ``recognise FOLDER`` skips and names the
links that leave the folder, and an error quotes a file's content only as a short, escaped excerpt."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from engine.cli import main
from engine.errors import DatasetError
from engine.shapes.dataset import Dataset
from engine.shapes.scheme import scheme_path


@pytest.fixture
def dataset(bad, tmp_path) -> Path:
    root = tmp_path / "ds"
    shutil.copytree(bad.good_dataset, root)
    return root


def with_scheme(root: Path, scheme: str) -> None:
    (root / "dataset.json").write_text(json.dumps({"format": "mien-dataset", "scheme": scheme}))


@pytest.mark.parametrize("where", ["absolute", "parent", "parent.json", "link"])
def test_a_scheme_outside_the_dataset_is_refused_whatever_its_name(dataset, tmp_path, where, one_error):
    """Values not ending in .json skipped the containment check: ``"/etc/passwd"`` was opened. Here the file
    outside is a valid scheme, so reading it would succeed: only the refusal stops it."""
    outside = tmp_path / ("secret.json" if where == "parent.json" else "secret")
    shutil.copy(scheme_path("face78"), outside)
    value = {"absolute": str(outside), "parent": "../secret", "parent.json": "../secret.json", "link": "scheme"}[where]
    if where == "link":
        (dataset / "scheme").symlink_to(outside)
    with_scheme(dataset, value)
    with pytest.raises(DatasetError, match=rf"path '{value}' points outside the dataset folder \(refused\)"):
        Dataset.open(dataset)
    rc = main(["eval-expressions", str(dataset), "--json"])
    line = one_error()
    assert rc == 2 and "points outside the dataset folder (refused)" in line, line


def test_a_scheme_file_inside_the_dataset_and_a_bundled_name_are_read(dataset, tmp_path, monkeypatch):
    shutil.copy(scheme_path("face78"), dataset / "my-scheme")  # inside, any name: read
    with_scheme(dataset, "my-scheme")
    assert Dataset.open(dataset).scheme.n_points == 78
    (tmp_path / "face78").write_text("not a scheme")  # a file named like a bundled scheme in the current folder
    monkeypatch.chdir(tmp_path)
    with_scheme(dataset, "face78")
    assert Dataset.open(dataset).scheme.n_points == 78  # the bundled one
    with_scheme(dataset, "nothing-here")
    with pytest.raises(DatasetError, match="scheme 'nothing-here' is neither a bundled scheme .* nor a file in"):
        Dataset.open(dataset)


def test_recognise_skips_and_names_links_leading_out_of_the_folder(bad, tmp_path, capsys):
    """``ln -s /etc/passwd rec/passwd.pts`` was followed and its first line quoted in the error."""
    rec = tmp_path / "rec"
    rec.mkdir()
    secret = tmp_path / "secret.pts"
    secret.write_text("root:x:0:0:root:/root:/bin/bash\n")
    (rec / "passwd.pts").symlink_to(secret)
    (rec / "face.pts").write_bytes(bad.face_pts.read_bytes())
    rc = main(["recognise", str(rec)])
    captured = capsys.readouterr()
    assert rc == 0 and "root:x" not in captured.err + captured.out, captured
    assert f"warning: {rec / 'passwd.pts'}: a link leading out of {rec}; skipped" in captured.err
    assert captured.out.startswith(f"{rec / 'face.pts'}: ") and len(captured.out.splitlines()) == 1


def test_errors_quote_a_file_only_as_a_short_escaped_excerpt(tmp_path, one_error):
    long_line = "secret\x1b[31m" + "y" * 5000
    for name, text in (("points.pts", f"version: 1\nn_points: 3\n{{\n{long_line}\n}}\n"),
                       ("count.pts", f"version: 1\nn_points: {long_line}\n{{\n}}\n")):
        (tmp_path / name).write_text(text)
        rc = main(["recognise", str(tmp_path / name)])
        line = one_error()
        assert rc == 2 and "\x1b" not in line and "\\x1b" in line and len(line) < 200 + len(str(tmp_path)), line
