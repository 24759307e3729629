"""Messages that named the wrong thing or nothing (issue 23: 19): a reference given as imglab XML (read by
``--landmarks``, said to be 'not a readable image' by ``--like``), and eval-synthesis's photo whose landmarks lie
outside it (named no file)."""

from __future__ import annotations

import pytest

from engine.cli import main


@pytest.fixture
def one_xml(bad, tmp_path):
    """The test face's landmarks as a one-face imglab XML file."""
    xml = tmp_path / "one.xml"
    assert main(["convert", str(bad.face_pts), str(xml), "--format", "imglab"]) == 0
    return xml


def test_an_xml_reference_is_read_as_landmarks_wherever_they_are_taken(bad, one_xml, tmp_path, capsys):
    out = tmp_path / "x.png"
    rc = main(["synth", str(bad.face), "--landmarks", str(bad.face_pts), "--from", "neutral", "--like", str(one_xml),
               "--fast", "-o", str(out)])
    assert rc == 0 and out.is_file(), capsys.readouterr().err
    assert main(["recognise", str(one_xml), "--json"]) == 0
    assert f'"file": "{one_xml}"' in capsys.readouterr().out


def test_eval_synthesis_names_the_photo_whose_landmarks_lie_outside_it(bad, one_error):
    folder = bad.folder_with("far", shape=bad.bad_shapes["far-outside.pts"][0])
    rc = main(["eval-synthesis", str(folder), "--expressions", "happy", "--strengths", "1", "--fast"])
    line = one_error()
    assert rc == 2 and f"{folder / 'a.png'} with a.pts: source shape lies far outside the" in line, line
