"""`mien batch`: outputs per photo and expression, failures listed and never fatal, resumable, metadata kept, the
same pixels from one process, a process pool and a Dask cluster."""

import os

import cv2
import numpy as np
import pytest
from PIL import Image

import resources
from engine.workflows.batch import BatchProgress, BatchSettings, JobResult, find_photos, parse_expressions, plan, process
from engine.workflows.batch_dask import run_dask
from engine.workflows.batch_local import run_local
from engine.cli import main
from engine.errors import MienError
from engine.files.metadata import read_metadata

EINSTEIN = resources.path("samples", "einstein.jpg")
EINSTEIN_PTS = resources.path("samples", "einstein.pts")


def test_parse_expressions():
    assert parse_expressions("happy=1,surprise=0.8") == [("happy1", {"happy": 1.0}), ("surprise0.8", {"surprise": 0.8})]
    assert parse_expressions("happy=0.5+sad=0.3, neutral,fear-moderate") == [
        ("happy0.5+sad0.3", {"happy": 0.5, "sad": 0.3}), ("neutral", {}), ("fear0.5", {"fear": 0.5})]
    assert [label for label, _ in parse_expressions("all")] == ["happy1", "sad1", "angry1", "fear1", "disgust1",
                                                                "surprise1"]
    for bad, why in [("grumpy=1", "none of"), ("happy=x", "not a number"), ("happy=1,,sad=1", "empty"),
                     ("happy=1+happy=0.5", "twice in one blend"), ("happy=1,happy=1", "asked for twice")]:
        with pytest.raises(MienError, match=why):
            parse_expressions(bad)


def test_plan_keeps_the_layout_and_never_reads_its_own_outputs(tmp_path):
    (tmp_path / "in" / "a").mkdir(parents=True)
    for name in ("in/x.jpg", "in/a/y.png", "in/a/notes.txt", "in/.hidden.jpg", "in/out/old_happy1.jpg"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(b"")
    out = tmp_path / "in" / "out"
    settings = BatchSettings.build(parse_expressions("happy=1,sad=0.5"), format=".png")
    jobs = plan([tmp_path / "in", tmp_path / "in" / "x.jpg"], out, settings)
    assert [j.photo.name for j in jobs] == ["y.png", "x.jpg"]  # sorted, x.jpg once, the output folder left out
    assert jobs[0].outputs == (out / "a" / "y_happy1.png", out / "a" / "y_sad0.5.png")
    with pytest.raises(MienError, match="no such file"):
        find_photos([tmp_path / "missing"])


def test_progress_line_gives_rate_and_eta():
    class Log:
        def __init__(self):
            self.text = ""

        def write(self, s):
            self.text += s

        def flush(self):
            pass

    log = Log()
    bar = BatchProgress(4, log)
    bar.start -= 10.0  # two photos in ten seconds
    bar(JobResult(EINSTEIN))
    bar(JobResult(EINSTEIN, "bad"))
    bar.draw(force=True)
    assert "2/4, 1 failed" in log.text and "0.20 photos/s" in log.text and "ETA 0:10" in log.text


@pytest.fixture
def photo_folder(tmp_path):
    """Two small photos with their landmarks beside them (one in a sub-folder, tagged), and a broken one."""
    folder = tmp_path / "photos"
    (folder / "sub").mkdir(parents=True)
    image = cv2.imread(str(EINSTEIN))
    pts = np.loadtxt(EINSTEIN_PTS, skiprows=3, max_rows=68)
    x0, y0 = 250, 150  # a crop around the face keeps the test quick
    crop = image[y0:y0 + 401, x0:x0 + 301]
    cv2.imwrite(str(folder / "a.png"), crop)
    Image.fromarray(crop[:, :, ::-1]).save(folder / "sub" / "b.jpg", dpi=(200, 200), quality=95)
    for stem in ("a", "sub/b"):
        lines = ["version: 1", "n_points: 68", "{"] + [f"{x - x0:.3f} {y - y0:.3f}" for x, y in pts] + ["}"]
        (folder / f"{stem}.pts").write_text("\n".join(lines) + "\n")
    (folder / "broken.jpg").write_bytes(b"\xff\xd8 not really a jpeg")
    return folder


def test_batch_cli_lists_failures_and_resumes(photo_folder, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["batch", str(photo_folder), "-o", str(out), "--expressions", "happy=1,surprise=0.8", "--fast",
            "--workers", "2", "--save-landmarks"]
    assert main(argv) == 1  # one photo failed: reported, not fatal
    captured = capsys.readouterr()
    assert "broken.jpg: not a readable image" in captured.err and "2 photos rendered" in captured.out
    assert "photos/s" in captured.err and "ETA" in captured.err
    names = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert names == [".mien-batch.json", "a_happy1.png", "a_happy1.pts", "a_surprise0.8.png", "a_surprise0.8.pts",
                     "failures.tsv", "sub/b_happy1.jpg", "sub/b_happy1.pts", "sub/b_surprise0.8.jpg",
                     "sub/b_surprise0.8.pts"]
    assert "broken.jpg" in (out / "failures.tsv").read_text()
    assert read_metadata(out / "sub" / "b_happy1.jpg").dpi == (200, 200)
    happy = cv2.imread(str(out / "a_happy1.png"))
    assert happy.shape == (401, 301, 3) and np.abs(happy.astype(int) - cv2.imread(str(photo_folder / "a.png"))).max() > 30

    (photo_folder / "broken.jpg").unlink()
    (out / "a_surprise0.8.png").unlink()
    stamp = os.stat(out / "a_happy1.png").st_mtime_ns
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "1 already done, 1 to do" in captured.err and "0 failed" in captured.out
    assert os.stat(out / "a_happy1.png").st_mtime_ns == stamp  # finished outputs are not redone
    assert (out / "a_surprise0.8.png").exists() and not (out / "failures.tsv").exists()

    assert main(argv[:5] + ["happy=1"]) == 2  # other settings into the same folder: refused, nothing mixed
    assert "other settings" in capsys.readouterr().err


def _jobs(photo_folder, out):
    (photo_folder / "broken.jpg").unlink()
    settings = BatchSettings.build(parse_expressions("sad=1"), exact=False)
    return plan([photo_folder], out, settings), settings


def test_pool_and_single_process_give_the_same_pixels(photo_folder, tmp_path):
    jobs, settings = _jobs(photo_folder, tmp_path / "one")
    assert all(r.ok for r in run_local(jobs, settings, workers=1))
    pool_jobs = plan([photo_folder], tmp_path / "pool", settings)
    assert all(r.ok for r in run_local(pool_jobs, settings, workers=2))
    for a, b in zip(jobs, pool_jobs):
        assert np.array_equal(cv2.imread(str(a.outputs[0])), cv2.imread(str(b.outputs[0])))


def test_dask_local_cluster_gives_the_same_pixels(photo_folder, tmp_path):
    distributed = pytest.importorskip("dask.distributed", reason="Dask is optional: pip install 'mien[dask]'")
    jobs, settings = _jobs(photo_folder, tmp_path / "dask")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        results = run_dask(jobs, settings, cluster.scheduler_address, window=1)
    assert sorted(r.photo.name for r in results if r.ok) == ["a.png", "b.jpg"]
    for job in jobs:
        again = process(job, settings)  # finished: nothing is written twice
        assert again.ok and again.written == 0
    ref = plan([photo_folder], tmp_path / "ref", settings)
    run_local(ref, settings, workers=1)
    for a, b in zip(jobs, ref):
        assert np.array_equal(cv2.imread(str(a.outputs[0])), cv2.imread(str(b.outputs[0])))


def test_dask_unreachable_scheduler_is_one_line(tmp_path, capsys, photo_folder):
    pytest.importorskip("dask.distributed", reason="Dask is optional: pip install 'mien[dask]'")
    (photo_folder / "broken.jpg").unlink()
    rc = main(["batch", str(photo_folder), "-o", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9"])
    assert rc == 2 and "cannot reach the Dask scheduler" in capsys.readouterr().err


def test_batch_regions_hold_the_mouth(photo_folder, tmp_path, capsys):
    (photo_folder / "broken.jpg").unlink()
    out = tmp_path / "out"
    rc = main(["batch", str(photo_folder / "a.png"), "-o", str(out), "--expressions", "surprise=1", "--region",
               "mouth=0", "--from", "neutral", "--fast", "--workers", "1", "--save-landmarks"])
    assert rc == 0, capsys.readouterr().err
    from engine.shapes.shapes_io import read_landmarks

    before = read_landmarks(photo_folder / "a.pts")
    after = read_landmarks(out / "a_surprise1.pts")[:68]
    moved = np.linalg.norm(after - before, axis=1)
    assert moved[48:68].max() < 0.25 * moved[17:27].max()  # brows rise, the mouth holds (blend leak < 5 %)


def test_batch_like_copies_a_references_expression_as_synth_does(photo_folder, tmp_path, capsys):
    """--like REF adds one output per photo, named for the reference; its landmarks are what `mien synth --like`
    gives the same photo (an independent path: one call per photo)."""
    from engine.expressions.expression import load_default_expression_model
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import read_landmarks, write_landmarks

    (photo_folder / "broken.jpg").unlink()
    scheme = load_scheme("face78")
    face = scheme.coerce(read_landmarks(photo_folder / "a.pts"))[0]
    ref = tmp_path / "surprised.pts"
    write_landmarks(ref, load_default_expression_model().target_shape(face, "neutral", {"surprise": 1.0}) * 1.4,
                    scheme)
    out = tmp_path / "out"
    rc = main(["batch", str(photo_folder / "a.png"), "-o", str(out), "--like", str(ref), "--like-strength", "0.8",
               "--from", "neutral", "--fast", "--workers", "1", "--save-landmarks"])
    assert rc == 0, capsys.readouterr().err
    assert "1 photos × 1 outputs" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == [".mien-batch.json", "a_like-surprised0.8.png",
                                                    "a_like-surprised0.8.pts"]
    got = read_landmarks(out / "a_like-surprised0.8.pts")
    assert np.abs(got - face).max() > 2  # px: the copy moved the face
    assert main(["synth", str(photo_folder / "a.png"), "--landmarks", str(photo_folder / "a.pts"), "--from",
                 "neutral", "--like", str(ref), "--strength", "0.8", "--fast", "-o", str(tmp_path / "one.png"),
                 "--save-landmarks", str(tmp_path / "one.pts")]) == 0
    np.testing.assert_allclose(got[:68], read_landmarks(tmp_path / "one.pts"), atol=2e-3)  # synth: the 68 it got
    assert main(["batch", str(photo_folder), "-o", str(tmp_path / "x"), "--like", str(tmp_path / "none.pts")]) == 2
    assert "none.pts" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_batch_detail_zero_is_the_warp_alone_and_a_setting_of_its_own(photo_folder, tmp_path, capsys):
    """--detail 0 renders the warp alone: the same landmarks as the default, pixels apart only on the folds; it is a
    setting (a folder rendered with one is not resumed with another); the default keeps the manifests of before."""
    (photo_folder / "broken.jpg").unlink()
    out = {}
    for d in ("0", "1"):
        folder = tmp_path / f"d{d}"
        assert main(["batch", str(photo_folder / "a.png"), "-o", str(folder), "--expressions", "angry=1", "--from",
                     "neutral", "--fast", "--workers", "1", "--detail", d, "--save-landmarks"]) == 0
        out[d] = (cv2.imread(str(folder / "a_angry1.png")).astype(int), (folder / "a_angry1.pts").read_text())
    assert out["0"][1] == out["1"][1]  # the same geometry
    diff = np.abs(out["0"][0] - out["1"][0]).max(axis=2)
    assert diff.max() > 3 and (diff > 0).mean() < 0.2  # the folds show, and only there
    capsys.readouterr()
    assert main(["batch", str(photo_folder / "a.png"), "-o", str(tmp_path / "d0"), "--expressions", "angry=1",
                 "--from", "neutral", "--fast", "--workers", "1", "--save-landmarks"]) == 2
    assert "other settings" in capsys.readouterr().err
    assert "detail" not in BatchSettings.build(parse_expressions("sad=1")).record()
    assert BatchSettings.build(parse_expressions("sad=1"), detail=0.0).record()["detail"] == 0.0
    assert main(["batch", str(photo_folder / "a.png"), "-o", str(tmp_path / "bad"), "--detail", "4"]) == 2
    assert "--detail" in capsys.readouterr().err
