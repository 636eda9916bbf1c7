"""softraster batch: manifests expand to stable ids, corpora render and resume, GPU folders are
cross-checked, and local processes and a Dask cluster give the same bytes.

Scenes are tiny (96 x 54) and rendered with the NumPy backend, so that worker processes need
no Numba compile (the Numba backend's bit-identity is tests/test_numba_backend.py's job).
"""

from __future__ import annotations

import hashlib
import io
import json
import multiprocessing
import os
import signal
import socket
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_array_equal
from PIL import Image

from softraster import __version__
from softraster.batch import LocalExecutor, Options, check_corpus, load_manifest, parse_manifest, render_corpus
from softraster.batch.executors import LostWorkerError
from softraster.batch.progress import Progress
from softraster.cli import main
from softraster.digest import scene_sha256
from softraster.errors import SceneError
from softraster.figures import figure_scene
from softraster.render import render
from softraster.scene import OrbitCamera
from softraster.testing.baseline import load_baseline

REPO = Path(__file__).resolve().parents[1]
NUMPY = Options(backend="numpy")

CYLINDERS = """
[[sweep]]
scenes = ["fig2-top", "fig1-top"]
phi_degrees = [0, 45]
size = "96x54"
"""
MANIFEST = CYLINDERS + """
[[sweep]]
scenes = ["fig3-lit-front"]
size = [96, 54]
shading = "normals"
mode = ["indexed", "soup"]
"""
IDS = ["fig2-top_phi0_96x54", "fig2-top_phi45_96x54", "fig1-top_phi0_96x54", "fig1-top_phi45_96x54",
       "fig3-lit-front_96x54_normals_indexed", "fig3-lit-front_96x54_normals_soup"]


def write(folder: Path, text: str, name: str = "corpus.toml") -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(text).lstrip("\n"), encoding="utf-8")
    return path


def png_pixels(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def folder_bytes(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    """The MANIFEST rendered once by two local worker processes: (manifest path, folder, outcome)."""
    tmp = tmp_path_factory.mktemp("corpus")
    path = write(tmp, MANIFEST)
    outcome = render_corpus(load_manifest(path), tmp / "out", LocalExecutor(2), NUMPY)
    return path, tmp / "out", outcome


@pytest.fixture(scope="module")
def cylinders(corpus):
    """The first sweep only (4 entries, no Armadillo: quick to cross-check), from ``corpus``'s files."""
    path = write(corpus[0].parent, CYLINDERS, "cylinders.toml")
    return path, corpus[1]


# ---- manifests ---------------------------------------------------------------------------


def test_manifest_expands_scenes_times_sweeps_in_order_with_readable_ids():
    m = parse_manifest(MANIFEST)
    assert [e.id for e in m.entries] == IDS
    e = m.entries[1]
    assert (e.scene, e.path, e.parameters) == ("fig2-top", None, {"phi_degrees": 45.0, "size": (96, 54)})
    assert m.entries[5].to_dict() == {"scene": "fig3-lit-front", "size": [96, 54], "shading": "normals", "mode": "soup"}


def test_ids_depend_only_on_the_parameters():
    one = parse_manifest('[[sweep]]\nscenes = ["fig2-top"]\nphi_degrees = [90]\ntheta = 0.8\nradius = 12.5\n')
    more = parse_manifest('[[sweep]]\nscenes = ["fig1-top", "fig2-top"]\nphi_degrees = [0, 22.5, 90]\n'
                          'theta = [0.8]\nradius = [7, 12.5]\n')
    assert one.entries[0].id == "fig2-top_phi90_theta0.8rad_r12.5"
    assert one.entries[0].id in [e.id for e in more.entries]
    assert "fig1-top_phi22.5_theta0.8rad_r7" in [e.id for e in more.entries]
    assert len(more.entries) == 2 * 3 * 2


def test_a_sheet_stands_for_its_views_and_scene_files_go_by_their_stem(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "my scene.toml").write_text((REPO / "scenes" / "cylinder-and-armadillo.toml").read_text())
    m = parse_manifest('[[sweep]]\nscenes = ["fig3", "sub/my scene.toml"]\nsize = [[8, 8], "16x9"]\n', tmp_path)
    ids = [e.id for e in m.entries]
    assert ids[:2] == ["fig3-lit-front_8x8", "fig3-lit-front_16x9"] and len(ids) == 14
    assert ids[-1] == "my-scene_16x9" and m.entries[-1].path == tmp_path / "sub" / "my scene.toml"


@pytest.mark.parametrize("text, message", [
    ('[[sweep]]\nscenes = ["fig2-top"]\nphi_degree = [0]\n', "<manifest>:3: [[sweep]] #1: unknown key 'phi_degree' (did you mean 'phi_degrees'?)"),
    ('[[sweep]]\nscenes = ["fig2-top"]\nphi = 1\nphi_degrees = [0]\n', "<manifest>:4: [[sweep]] #1: phi_degrees: give 'phi' (radians) or 'phi_degrees', not both"),
    ('[[sweep]]\nscenes = ["fig2-top"]\nphi = [0, 30]\n', "<manifest>:3: [[sweep]] #1: phi[1]: phi = 30 is in radians, and 30 rad is 1,718.9 degrees, more than a full turn; for 30 degrees write phi_degrees"),
    ('[[sweep]]\nscenes = ["fig2-top"]\n\nradius = []\n', "<manifest>:4: [[sweep]] #1: radius: an empty list gives no entries"),
    ('[[sweep]]\nscenes = ["fig2-top"]\nradius = [1, -2]\n', "<manifest>:3: [[sweep]] #1: radius[1]: expected a number > 0, got -2 (an integer)"),
    ('[[sweep]]\nscenes = ["fig2-top"]\nsize = "96 by 54"\n', "<manifest>:3: [[sweep]] #1: size: expected \"WxH\" such as \"1280x720\" or [W, H]"),
    ('[[sweep]]\nscenes = ["fig2-top"]\nsize = [[0, 5]]\n', "<manifest>:3: [[sweep]] #1: size[0]: expected an integer in 1..16384, got 0"),
    ('[[sweep]]\nscenes = ["fig2-top"]\nshading = "normal"\n', "[[sweep]] #1: shading: expected one of 'lit', 'normals', got 'normal' (did you mean 'normals'?)"),
    ('[[sweep]]\nscenes = ["fig2-tpo"]\n', "<manifest>:2: [[sweep]] #1: scenes[0]: unknown scene 'fig2-tpo': not a figure view, a figure sheet or a .toml file (did you mean 'fig2-top'?)"),
    ('[[sweep]]\nscenes = ["nowhere.toml"]\n', "[[sweep]] #1: scenes[0]: scene file not found: nowhere.toml"),
    ('[[sweep]]\nmode = "soup"\n', "<manifest>:1: [[sweep]] #1: missing key 'scenes'"),
    ('[sweep]\nscenes = ["fig2-top"]\n', "write [[sweep]] (an array of tables), not [sweep]"),
    ('scenes = ["fig2-top"]\n', "<manifest>:1: top level: scenes: 'scenes' belongs in a [[sweep]] table"),
    ('# nothing\n', "no [[sweep]] table"),
    ('[[sweep]]\nscenes = ["fig2-top"]\n[[sweep]]\nscenes = ["fig2"]\n', "[[sweep]] #2: scenes: entry id 'fig2-top' is made twice (also by [[sweep]] #1)"),
    ('[[sweep]]\nscenes = "fig2-top\n', "<manifest>:2:19: invalid TOML: Illegal character"),
])  # fmt: skip
def test_manifest_errors_name_the_line_table_and_key(text, message):
    with pytest.raises(SceneError) as info:
        parse_manifest(text)
    assert message in str(info.value)


def test_degrees_beyond_a_turn_are_as_written():
    from softraster.batch.task import entry_scene, load_base

    entry = parse_manifest('[[sweep]]\nscenes = ["fig2-top"]\nphi_degrees = 400\ntheta_degrees = -450\n').entries[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no AngleWarning: degrees were meant
        camera = entry_scene(load_base(entry).scene(), entry).camera
    assert (camera.phi, camera.theta, camera.radius) == (np.radians(400.0), np.radians(-450.0), 20.0)


def test_a_bad_manifest_exits_2_before_touching_the_folder(tmp_path, capsys):
    path = write(tmp_path, '[[sweep]]\nscenes = ["fig2-top"]\nradius = "far"\n')
    assert main(["batch", str(path), "-o", str(tmp_path / "out")]) == 2
    assert "corpus.toml:3: [[sweep]] #1: radius: expected a finite number, got 'far' (a string)" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_orbiting_a_scene_file_with_a_camera_matrix_is_refused_before_rendering(tmp_path, capsys):
    write(tmp_path, "[camera]\nmatrix = [[1,0,0,0],[0,1,0,0],[0,0,1,-5],[0,0,0,1]]\n", "fixed.toml")
    path = write(tmp_path, '[[sweep]]\nscenes = ["fixed.toml"]\nphi_degrees = 30\n')
    assert main(["batch", str(path), "-o", str(tmp_path / "out"), "--backend", "numpy"]) == 2
    assert "fixed.toml has a camera matrix, so phi_degrees cannot orbit it" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


# ---- rendering and the index -------------------------------------------------------------


def test_the_corpus_holds_each_entrys_render_and_an_index_of_hashes(corpus):
    path, out, outcome = corpus
    assert sorted(outcome.rendered) == sorted(IDS) and not outcome.skipped and not outcome.failed
    index = json.loads((out / "index.json").read_text())
    assert index["softraster"] == __version__ and index["manifest"] == "corpus.toml"
    assert [r["id"] for r in index["entries"]] == IDS  # manifest order, whatever order they finished in
    for record in index["entries"]:
        png = out / record["outputs"]["png"]["file"]
        assert png.name == record["id"] + ".png"
        assert hashlib.sha256(png.read_bytes()).hexdigest() == record["outputs"]["png"]["sha256"]
        assert record["softraster"] == __version__ and record["renderer"] == "softraster numpy"
    assert sorted(p.name for p in out.iterdir()) == sorted([f"{i}.png" for i in IDS] + ["index.json"])
    # the entry is the figure with the sweep's camera: rendered here, independently of the batch
    cam = figure_scene("fig2-top").camera
    scene = figure_scene("fig2-top", width=96, height=54).replace(camera=OrbitCamera(np.radians(45.0), cam.theta, cam.radius))
    assert_array_equal(png_pixels(out / "fig2-top_phi45_96x54.png"), render(scene).color)
    soup = figure_scene("fig3-normals-front", mode="soup", width=96, height=54)
    assert_array_equal(png_pixels(out / "fig3-lit-front_96x54_normals_soup.png"), render(soup).color)


def test_bounds_are_a_stored_reference_written_reproducibly(tmp_path):
    path = write(tmp_path, '[[sweep]]\nscenes = ["fig2-top"]\nsize = "64x36"\n')
    options = Options(backend="numpy", bounds=True, subpixel_bits=4)
    render_corpus(load_manifest(path), tmp_path / "a", LocalExecutor(1), options)
    record = json.loads((tmp_path / "a" / "index.json").read_text())["entries"][0]
    assert record["outputs"]["bounds"]["file"] == "fig2-top_64x36.npz"
    assert record["outputs"]["bounds"]["subpixel_bits"] == 4
    # the pytest plugin's loader takes <id>.png + <id>.npz as an up-to-date stored reference
    stored = load_baseline(tmp_path / "a" / "fig2-top_64x36", scene_hash=record["scene_sha256"], version=__version__,
                           subpixel_bits=4)
    frame = render(figure_scene("fig2-top", width=64, height=36), tolerance=4)
    for name in ("lower", "upper", "reason"):
        assert_array_equal(getattr(stored.tolerance, name), getattr(frame.tolerance, name))
    assert_array_equal(stored.color, frame.color) and assert_array_equal(stored.covered, frame.covered)
    assert record["scene_sha256"] == scene_sha256(figure_scene("fig2-top", width=64, height=36))
    render_corpus(load_manifest(path), tmp_path / "b", LocalExecutor(1), options)
    assert folder_bytes(tmp_path / "a") == folder_bytes(tmp_path / "b")  # no time stamps in the .npz


def test_a_folder_that_is_not_a_batch_folder_is_left_alone(tmp_path, capsys):
    path = write(tmp_path, '[[sweep]]\nscenes = ["fig1-top"]\nsize = "8x8"\n')
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "fig1-top_8x8.png").write_bytes(b"mine")
    assert main(["batch", str(path), "-o", str(tmp_path / "out"), "--backend", "numpy"]) == 3
    assert "holds files but no index.json" in capsys.readouterr().err
    assert (tmp_path / "out" / "fig1-top_8x8.png").read_bytes() == b"mine"


def test_a_worker_builds_each_base_once_and_a_figure_travels_as_its_recipe(tmp_path):
    import pickle

    from softraster.batch.corpus import entry_scenes, load_bases, scene_digests
    from softraster.batch.task import render_entry

    write(tmp_path, (REPO / "scenes" / "cylinder-and-armadillo.toml").read_text(), "scene.toml")
    m = parse_manifest('[[sweep]]\nscenes = ["fig3-lit-front", "scene.toml"]\nsize = "32x18"\nphi_degrees = [0, 90]\n',
                       tmp_path)  # fmt: skip
    bases = load_bases(m)
    digests = scene_digests(entry_scenes(m, bases))
    assert len(m.entries) == 4 and len(bases) == 2  # one base per (scene, size, mode), not per entry
    assert len(pickle.dumps(bases[m.entries[0].source])) < 1000  # a figure travels as its recipe, no Armadillo
    shipped = pickle.loads(pickle.dumps(bases))  # what a worker receives, once
    figure, file = shipped[m.entries[0].source], shipped[m.entries[2].source]
    assert figure._scene is None and file._scene is not None  # a scene file's scene travels with its meshes
    one = render_entry(shipped, m.entries[0], NUMPY, digests[m.entries[0].id])
    built = figure._scene
    two = render_entry(shipped, m.entries[1], NUMPY, digests[m.entries[1].id])
    assert built is not None and figure._scene is built  # the second entry reused the scene built for the first
    assert one.files["png"] != two.files["png"]  # ... with its own camera


# ---- resuming ----------------------------------------------------------------------------


class Interrupted:
    """An executor that passes on ``after`` results of ``inner``, then stops as Ctrl-C would."""

    def __init__(self, inner, after: int):
        self.inner, self.after = inner, after

    def run(self, fn, bases, tasks):
        for n, item in enumerate(self.inner.run(fn, bases, tasks)):
            if n == self.after:
                raise KeyboardInterrupt
            yield item


def test_rerun_redoes_exactly_the_missing_and_corrupted_outputs(corpus, tmp_path):
    path, first, _ = corpus
    out = tmp_path / "out"
    out.mkdir()
    for name, data in folder_bytes(first).items():
        (out / name).write_bytes(data)
    (out / f"{IDS[1]}.png").unlink()
    (out / f"{IDS[4]}.png").write_bytes(b"\x89PNG truncated")
    before = {i: (out / f"{i}.png").stat().st_mtime_ns for i in IDS if i not in (IDS[1], IDS[4])}
    outcome = render_corpus(load_manifest(path), out, LocalExecutor(2), NUMPY)
    assert sorted(outcome.rendered) == sorted([IDS[1], IDS[4]])
    assert outcome.skipped == [i for i in IDS if i not in (IDS[1], IDS[4])]
    assert folder_bytes(out) == folder_bytes(first)
    assert before == {i: (out / f"{i}.png").stat().st_mtime_ns for i in before}  # not rewritten
    again = render_corpus(load_manifest(path), out, LocalExecutor(2), NUMPY)
    assert again.rendered == [] and again.skipped == IDS


def test_an_interrupted_run_keeps_what_it_wrote_and_the_next_finishes_the_rest(corpus, tmp_path):
    path, first, _ = corpus
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        render_corpus(load_manifest(path), out, Interrupted(LocalExecutor(1), after=2), NUMPY)
    recorded = [r["id"] for r in json.loads((out / "index.json").read_text())["entries"]]
    assert len(recorded) == 2
    outcome = render_corpus(load_manifest(path), out, LocalExecutor(2), NUMPY)
    assert sorted(outcome.skipped) == sorted(recorded) and sorted(outcome.rendered + recorded) == sorted(IDS)
    assert folder_bytes(out) == folder_bytes(first)


def test_ctrl_c_keeps_what_was_written_and_exits_130(tmp_path):
    """A real SIGINT to the command's process group (as a terminal's Ctrl-C) mid-run."""
    import subprocess
    import sys

    path = write(tmp_path, '[[sweep]]\nscenes = ["fig3-lit-front"]\nsize = "320x180"\nphi_degrees = '
                           + str(list(range(0, 360, 15))) + '\n')
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "softraster", "batch", str(path), "-o", str(out), "--backend", "numpy",
                             "--workers", "2"], stderr=subprocess.PIPE, text=True, env=env, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    lines = []
    for line in proc.stderr:  # the first entry has come back: the run is under way
        lines.append(line)
        if line.startswith("[1/24]"):
            os.killpg(proc.pid, signal.SIGINT)
            break
    rest = proc.stderr.read()
    assert proc.wait(timeout=120) == 130, "".join(lines) + rest
    assert "softraster: interrupted" in rest
    recorded = [r["id"] for r in json.loads((out / "index.json").read_text())["entries"]]
    assert 1 <= len(recorded) < 24
    names = {p.name for p in out.iterdir()}
    assert {f"{i}.png" for i in recorded} <= names and not [n for n in names if n.startswith(".")]  # no partial file
    outcome = render_corpus(load_manifest(path), out, LocalExecutor(2), NUMPY)
    assert sorted(outcome.skipped) == sorted(recorded) and len(outcome.rendered) == 24 - len(recorded)


def test_an_edited_scene_file_makes_its_entries_stale(tmp_path):
    scene = write(tmp_path, (REPO / "scenes" / "cylinder-and-armadillo.toml").read_text(), "scene.toml")
    path = write(tmp_path, '[[sweep]]\nscenes = ["scene.toml", "fig1-top"]\nsize = "48x27"\n')
    render_corpus(load_manifest(path), tmp_path / "out", LocalExecutor(1), NUMPY)
    scene.write_text(scene.read_text().replace("ambient = 0.05", "ambient = 0.5"))
    outcome = render_corpus(load_manifest(path), tmp_path / "out", LocalExecutor(1), NUMPY)
    assert outcome.rendered == ["scene_48x27"] and outcome.skipped == ["fig1-top_48x27"]


def test_a_lost_local_worker_costs_only_its_tasks(corpus, tmp_path):
    path, first, _ = corpus
    killed = []

    class KillOne:  # after the first result, kill a worker process of the pool
        def __init__(self, total):
            pass

        def update(self, entry_id, what):
            if not killed:
                child = multiprocessing.active_children()[0]
                child.kill()
                killed.append(child.pid)

        def close(self):
            pass

    outcome = render_corpus(load_manifest(path), tmp_path / "out", LocalExecutor(2), NUMPY, progress=KillOne)
    assert killed and sorted(outcome.rendered) == sorted(IDS) and not outcome.failed
    assert folder_bytes(tmp_path / "out") == folder_bytes(first)


def _dies_on_2(bases, n, threads):
    """A task that kills its worker process on n == 2, every time."""
    if n == 2:
        os._exit(1)
    return n * 10


def test_a_task_that_kills_its_worker_fails_alone():
    results = dict(LocalExecutor(2).run(_dies_on_2, None, [(n,) for n in range(6)]))
    assert {i: v for i, v in results.items() if i != 2} == {0: 0, 1: 10, 3: 30, 4: 40, 5: 50}
    assert isinstance(results[2], LostWorkerError) and "3 times" in str(results[2])


# ---- cross-checking a folder of GPU images -----------------------------------------------


def _gpu_folder(first: Path, folder: Path) -> Path:
    """The corpus as a GPU might have rendered it: one image wrong, one off by one code, one missing."""
    folder.mkdir()
    for i in IDS:
        (folder / f"{i}.png").write_bytes((first / f"{i}.png").read_bytes())
    wrong = png_pixels(first / f"{IDS[0]}.png").copy()
    wrong[20:23, 40:45] = (255, 0, 0)  # 15 pixels no correct implementation writes
    Image.fromarray(wrong).save(folder / f"{IDS[0]}.png")
    rounding = png_pixels(first / f"{IDS[2]}.png").copy()
    rounding[0, 0:7] -= 1  # clear-colour pixels (exact code 123.6, stored 124) at 123: rounding
    Image.fromarray(rounding).save(folder / f"{IDS[2]}.png")
    (folder / f"{IDS[3]}.png").unlink()
    return folder


def test_against_a_gpu_folder_summarises_worst_first_with_reports(corpus, tmp_path):
    path, first, _ = corpus
    gpu = _gpu_folder(first, tmp_path / "gpu")
    outcome = check_corpus(load_manifest(path), gpu, tmp_path / "report", LocalExecutor(2), NUMPY)
    rows = {r["id"]: r for r in outcome.rows}
    assert [r["id"] for r in outcome.rows][:3] == [IDS[0], IDS[3], IDS[2]]  # FAIL, missing, then most differing
    assert rows[IDS[0]]["status"] == "FAIL" and rows[IDS[0]]["unexplained"] == 15
    assert rows[IDS[2]]["status"] == "ok" and rows[IDS[2]]["counts"]["rounding"] == 7 and rows[IDS[2]]["differing"] == 7
    assert rows[IDS[3]]["status"] == "missing"
    assert all(rows[i]["status"] == "ok" and rows[i]["differing"] == 0 for i in (IDS[1], IDS[4], IDS[5]))
    assert outcome.exit_code() == 2
    summary = json.loads(outcome.summary_json.read_text())
    assert summary["counts"] == {"FAIL": 1, "missing": 1, "unreadable": 0, "error": 0, "ok": 4}
    assert [r["id"] for r in summary["entries"]] == [r["id"] for r in outcome.rows]
    report = tmp_path / "report" / rows[IDS[0]]["report"]
    assert report == tmp_path / "report" / "entries" / IDS[0] / "index.html" and report.is_file()
    assert f"href={rows[IDS[0]]['report']}" in outcome.summary_html.read_text()
    assert "report" not in rows[IDS[2]]  # only failing entries get one


def test_against_exit_codes(cylinders, tmp_path, capsys):
    path, first = cylinders
    gpu = _gpu_folder(first, tmp_path / "gpu")
    args = ["batch", str(path), "--against", str(gpu), "--backend", "numpy", "--workers", "2"]
    assert main(args + ["--report", str(tmp_path / "r1")]) == 2  # an image is missing
    out = capsys.readouterr().out
    assert f"{IDS[0]}: FAIL: 15 of 5,184 pixels differ" in out and f"{IDS[3]}: missing: no image {IDS[3]}.png" in out
    assert (tmp_path / "r1" / "summary.html").is_file() and (tmp_path / "r1" / "entries" / IDS[0]).is_dir()
    (gpu / f"{IDS[3]}.png").write_bytes((first / f"{IDS[3]}.png").read_bytes())
    assert main(args + ["--report", str(tmp_path / "r1")]) == 1  # one unexplained; the report replaced
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    assert main(args + ["--report", str(tmp_path / "mine")]) == 3  # not a softraster report: left alone
    assert (tmp_path / "mine" / "notes.txt").read_text() == "mine"
    (gpu / f"{IDS[0]}.png").write_bytes((first / f"{IDS[0]}.png").read_bytes())
    assert main(args + ["--report", str(tmp_path / "r2")]) == 0
    assert "4 entries: 4 ok" in capsys.readouterr().out
    Image.fromarray(np.zeros((10, 10, 3), np.uint8)).save(gpu / f"{IDS[1]}.png")
    assert main(args + ["--report", str(tmp_path / "r3")]) == 2
    assert f"{IDS[1]}.png is 10x10, the entry is 96x54" in capsys.readouterr().out


def test_against_an_image_whose_pixels_do_not_decode_is_unreadable(cylinders, tmp_path):
    path, first = cylinders
    gpu = _gpu_folder(first, tmp_path / "gpu")
    data = (first / f"{IDS[1]}.png").read_bytes()
    (gpu / f"{IDS[1]}.png").write_bytes(data[: len(data) // 2])  # a whole header: only decoding finds the cut
    outcome = check_corpus(load_manifest(path), gpu, tmp_path / "report", LocalExecutor(1), NUMPY)
    row = {r["id"]: r for r in outcome.rows}[IDS[1]]
    assert row["status"] == "unreadable" and "reference" not in row and "counts" not in row
    assert row["message"].startswith(f"{gpu / IDS[1]}.png: cannot decode image (OSError: ")
    assert outcome.exit_code() == 2


def test_against_takes_the_references_a_corpus_stored(cylinders, tmp_path, capsys):
    path, first = cylinders
    gpu = _gpu_folder(first, tmp_path / "gpu")
    stored = tmp_path / "stored"
    render_corpus(load_manifest(path), stored, LocalExecutor(2), Options(backend="numpy", bounds=True))
    (stored / f"{IDS[1]}.npz").write_bytes(b"PK damaged")
    rendered = check_corpus(load_manifest(path), gpu, tmp_path / "r1", LocalExecutor(2), NUMPY)
    reused = check_corpus(load_manifest(path), gpu, tmp_path / "r2", LocalExecutor(2), NUMPY, corpus=stored)
    how = {r["id"]: r.get("reference") for r in reused.rows}
    assert how[IDS[0]] == how[IDS[2]] == "stored" and how[IDS[3]] is None  # IDS[3] is missing from gpu/
    assert how[IDS[1]].startswith("rendered (the stored one is stale: ") and "not a readable baseline" in how[IDS[1]]
    strip = lambda rows: [{k: v for k, v in r.items() if k != "reference"} for r in rows]  # noqa: E731
    assert strip(reused.rows) == strip(rendered.rows)  # the same verdicts, counts and order
    args = ["batch", str(path), "--against", str(gpu), "--backend", "numpy", "--corpus", str(stored)]
    assert main(args + ["--report", str(tmp_path / "r3")]) == 2
    assert main(["batch", str(path), "-o", str(tmp_path / "x"), "--corpus", str(stored)]) == 2
    assert "--corpus goes with --against" in capsys.readouterr().err


# ---- progress ----------------------------------------------------------------------------


def test_progress_is_a_bar_on_a_terminal_and_lines_elsewhere():
    lines = io.StringIO()
    p = Progress(lines, 2, tty=False)
    p.update("a", "rendered (0.10 s)")
    p.update("b", "rendered (0.20 s)")
    p.close()
    assert lines.getvalue() == "[1/2] a rendered (0.10 s)\n[2/2] b rendered (0.20 s)\n"
    bar = io.StringIO()
    p = Progress(bar, 4, tty=True, width=8)
    p.update("a", "rendered")
    p.close()
    text = bar.getvalue()
    assert text.startswith("\r[##      ] 1/4  ") and " images/s  ETA " in text and text.endswith("\n")


# ---- Dask ----------------------------------------------------------------------------------


def test_the_test_extra_installs_the_dask_extra():
    """CI installs '.[test,gl]' only: the test extra must bring what the Dask tests need."""
    import tomllib

    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert extras["dask"] and set(extras["dask"]) <= set(extras["test"])


@pytest.fixture(scope="module")
def dask_cluster():
    """A LocalCluster of two worker processes (one thread each), for the module."""
    pytest.importorskip("distributed", reason="dask.distributed is not installed (pip install 'softraster[dask]')")
    from softraster.batch import DaskExecutor

    with DaskExecutor("local", workers=2) as executor:
        yield executor


@pytest.mark.dask
def test_a_scheduler_that_does_not_answer_is_bad_input(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed", reason="dask.distributed is not installed (pip install 'softraster[dask]')")
    from softraster.batch import executors

    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 1)
    path = write(tmp_path, '[[sweep]]\nscenes = ["fig1-top"]\nsize = "8x8"\n')
    with socket.socket() as s:  # a port nobody listens on: bound, never listening
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
        assert main(["batch", str(path), "-o", str(tmp_path / "out"), "--dask", address]) == 2
    assert f"cannot reach the Dask scheduler at {address}" in capsys.readouterr().err
    assert main(["batch", str(path), "-o", str(tmp_path / "out"), "--dask", address, "--workers", "2"]) == 2
    assert "--workers sets a local cluster's size" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.dask
def test_dask_gives_the_bytes_of_a_local_run(corpus, dask_cluster, tmp_path):
    path, first, _ = corpus
    outcome = render_corpus(load_manifest(path), tmp_path / "out", dask_cluster, NUMPY)
    assert sorted(outcome.rendered) == sorted(IDS) and not outcome.failed
    assert folder_bytes(tmp_path / "out") == folder_bytes(first)  # the PNGs and index.json
    workers = dask_cluster.client.scheduler_info()["workers"]
    assert len(workers) == 2


@pytest.mark.dask
def test_dask_cross_checks_like_the_local_executor(cylinders, dask_cluster, tmp_path):
    path, first = cylinders
    gpu = _gpu_folder(first, tmp_path / "gpu")
    local = check_corpus(load_manifest(path), gpu, tmp_path / "local", LocalExecutor(2), NUMPY)
    dask = check_corpus(load_manifest(path), gpu, tmp_path / "dask", dask_cluster, NUMPY)
    assert dask.rows == local.rows and dask.summary_json.read_bytes() == local.summary_json.read_bytes()


@pytest.mark.dask
def test_a_lost_dask_worker_costs_only_its_tasks(dask_cluster, tmp_path):
    """Kill a worker that holds a task as the first result arrives; its tasks run again elsewhere."""
    path = write(tmp_path, '[[sweep]]\nscenes = ["fig3-lit-front", "fig3-lit-back"]\nsize = "160x90"\n'
                           'phi_degrees = [0, 45, 90]\n')
    local = render_corpus(load_manifest(path), tmp_path / "local", LocalExecutor(2), NUMPY)
    client, lost = dask_cluster.client, []

    class KillBusyWorker:
        def __init__(self, total):
            pass

        def update(self, entry_id, what):
            busy = [w for w, keys in client.processing().items() if keys]
            if not lost and busy:
                lost.append((busy[0], len(client.processing()[busy[0]])))
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                os.kill(pid, signal.SIGKILL)  # as a machine that goes away: no goodbye

        def close(self):
            pass

    outcome = render_corpus(load_manifest(path), tmp_path / "dask", dask_cluster, NUMPY, progress=KillBusyWorker)
    assert lost and lost[0][1] >= 1  # the killed worker held at least one unfinished task
    assert not outcome.failed and sorted(outcome.rendered) == sorted(local.rendered)
    assert folder_bytes(tmp_path / "dask") == folder_bytes(tmp_path / "local")
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it: the cluster is whole for later tests
