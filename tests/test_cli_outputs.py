"""The command line's one output rule (``softraster.cli._output``), subcommand by subcommand:
each runs twice in a row in one folder, and what it writes, refuses and exits with is exact."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from softraster.cli import COMMANDS, build_parser, main
from softraster.cli._output import REPORT_MARKER
from softraster.compare import load_image
from softraster.figures import FIGURES, figure_scene
from softraster.images import save_png
from softraster.render import render

SMALL = ["--width", "160", "--height", "90"]
EXISTS = "not written: {} exists; pass --force to replace it (nothing was written)\n"


def tree(folder):
    """Every file under ``folder``, relative, sorted (hidden and temporary files too)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


@pytest.fixture
def here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture(scope="module")
def top_image():
    return render(figure_scene("fig2-top", width=160, height=90)).color


def test_render_twice_refuses_the_second_time_exit_3_then_force_replaces(here, capsys, top_image):
    assert main(["render", "fig2-top", "-o", "a.png", *SMALL]) == 0
    assert main(["render", "fig2-top", "-o", "a.png", *SMALL]) == 3
    assert capsys.readouterr().err == "softraster render: " + EXISTS.format("a.png")
    assert main(["render", "fig2-top", "-o", "a.png", *SMALL, "--force"]) == 0
    assert main(["render", "fig2-top", "-o", "a.png", *SMALL, "-f"]) == 0
    assert tree(here) == ["a.png"]


def test_compare_twice_writes_nothing_unless_named(here, capsys, top_image):
    save_png(here / "a.png", top_image)
    save_png(here / "b.png", top_image)
    for _ in range(2):
        assert main(["compare", "a.png", "b.png"]) == 0
    assert tree(here) == ["a.png", "b.png"]


def test_crosscheck_twice_replaces_its_own_report(here, capsys, top_image):
    save_png(here / "gpu.png", top_image)
    args = ["crosscheck", "fig2-top", *SMALL, "--against", "gpu.png"]
    for _ in range(2):
        assert main(args) == 0
        out = capsys.readouterr().out
        assert out.splitlines()[-1] == "report: crosscheck-fig2-top/index.html"
    report = ["classes.png", "difference.png", "index.html", "other.png", "reference.png", "report.json", REPORT_MARKER]
    assert tree(here) == sorted(["gpu.png"] + [f"crosscheck-fig2-top/{n}" for n in report])
    # a failing image replaces the passing report, and the verdict follows
    bad = top_image.copy()
    bad[40:50, 70:90] = 255 - bad[40:50, 70:90]
    save_png(here / "gpu.png", bad, overwrite=True)
    assert main(args) == 1
    assert json.loads((here / "crosscheck-fig2-top" / "report.json").read_text())["ok"] is False
    assert tree(here) == sorted(["gpu.png"] + [f"crosscheck-fig2-top/{n}" for n in report])


@pytest.mark.parametrize("contents", [{"reference.png": b"mine"}, {"report.json": b"{}", "notes.txt": b"x"}])
def test_crosscheck_never_writes_into_a_folder_that_is_not_a_report_exit_3(here, capsys, top_image, contents):
    save_png(here / "gpu.png", top_image)
    (here / "out").mkdir()
    for name, data in contents.items():
        (here / "out" / name).write_bytes(data)
    assert main(["crosscheck", "fig2-top", *SMALL, "--against", "gpu.png", "--report", "out"]) == 3
    err = capsys.readouterr().err
    assert err == (f"softraster crosscheck: not written: report folder out is not empty and is not a softraster "
                   f"report (no {REPORT_MARKER} file): it is left alone; name a new or empty folder with --report\n")
    assert tree(here / "out") == sorted(contents) and all((here / "out" / n).read_bytes() == d for n, d in contents.items())
    assert tree(here) == sorted(["gpu.png"] + [f"out/{n}" for n in contents])  # no partial report beside it


def test_crosscheck_writes_into_an_empty_folder_and_refuses_a_file(here, capsys, top_image):
    save_png(here / "gpu.png", top_image)
    (here / "empty").mkdir()
    assert main(["crosscheck", "fig2-top", *SMALL, "--against", "gpu.png", "--report", "empty"]) == 0
    assert (here / "empty" / REPORT_MARKER).is_file() and (here / "empty" / "index.html").is_file()
    (here / "file").write_text("x")
    assert main(["crosscheck", "fig2-top", *SMALL, "--against", "gpu.png", "--report", "file"]) == 3
    assert (here / "file").read_text() == "x"


def test_crosscheck_report_dash_is_bad_input_and_makes_no_folder(here, capsys, top_image):
    save_png(here / "gpu.png", top_image)
    assert main(["crosscheck", "fig2-top", *SMALL, "--against", "gpu.png", "--report", "-"]) == 2
    assert "cannot go to stdout" in capsys.readouterr().err
    assert tree(here) == ["gpu.png"]
    assert main(["crosscheck", "fig2-top", *SMALL, "--against", "gpu.png", "--no-report"]) == 0
    assert tree(here) == ["gpu.png"]


def test_a_failed_crosscheck_leaves_the_previous_report(here, capsys, top_image, monkeypatch):
    save_png(here / "gpu.png", top_image)
    args = ["crosscheck", "fig2-top", *SMALL, "--against", "gpu.png"]
    assert main(args) == 0
    before = {n: (here / n).read_bytes() for n in tree(here)}

    def broken(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr("softraster.crosscheck.write_report", broken)
    assert main(args) == 2 and "disk full" in capsys.readouterr().err
    assert {n: (here / n).read_bytes() for n in tree(here)} == before  # no partial folder either


@pytest.mark.gl
def test_crosscheck_of_a_sheet_twice(here, capsys):
    args = ["crosscheck", "fig2", *SMALL]
    for _ in range(2):
        assert main(args) == 0
    views = ("fig2-default", "fig2-top", "fig2-bottom")
    out = capsys.readouterr().out.splitlines()
    assert out[-3:] == [f"report: crosscheck-fig2/{v}/index.html" for v in views]
    assert sorted(p.name for p in (here / "crosscheck-fig2").iterdir()) == sorted([REPORT_MARKER, *views])
    for v in views:
        assert json.loads((here / "crosscheck-fig2" / v / "report.json").read_text())["ok"] is True


def test_bench_output_twice_refuses_without_force(here, capsys):
    args = ["bench", "fig2-top", "--width", "32", "--height", "18", "--backend", "numpy", "--mode", "indexed",
            "--repeat", "1", "-o", "bench.md"]
    assert main(args) == 0
    first = (here / "bench.md").read_text()
    assert "| fig2-top | indexed | numpy | 512 |" in first
    assert main(args) == 3
    assert capsys.readouterr().err.endswith("softraster bench: " + EXISTS.format("bench.md"))
    assert (here / "bench.md").read_text() == first
    assert main(args + ["--force"]) == 0
    assert tree(here) == ["bench.md"]


TETRAHEDRON = """ply
format ascii 1.0
element vertex 4
property float x
property float y
property float z
element face 4
property list uchar int vertex_indices
end_header
0 0 0
1 0 0
0 1 0
0 0 1
3 0 2 1
3 0 1 3
3 0 3 2
3 1 2 3
"""


def test_convert_twice_refuses_without_force(here, capsys):
    (here / "t.ply").write_text(TETRAHEDRON)
    assert main(["convert", "t.ply", "t.comp3811bin"]) == 0
    first = (here / "t.comp3811bin").read_bytes()
    assert "4 vertices, 4 triangles, 12 soup vertices" in capsys.readouterr().out
    assert main(["convert", "t.ply", "t.comp3811bin", "--center"]) == 3
    assert capsys.readouterr().err == "softraster convert: " + EXISTS.format("t.comp3811bin")
    assert (here / "t.comp3811bin").read_bytes() == first
    assert main(["convert", "t.ply", "t.comp3811bin", "--center", "-f"]) == 0
    assert (here / "t.comp3811bin").read_bytes() != first
    assert tree(here) == ["t.comp3811bin", "t.ply"]


def test_scenes_twice_writes_nothing(here, capsys):
    for _ in range(2):
        assert main(["scenes"]) == 0
        assert main(["scenes", "--names"]) == 0
    assert tree(here) == []


def test_refimages_checks_and_writes_the_folder_it_is_given(here, capsys):
    for _ in range(2):
        assert main(["refimages", "--write", "refs", "fig1-top"]) == 0
    assert tree(here) == ["refs/fig1-sheet.png", "refs/fig1-top.png"]  # fig1 has one view: its sheet too
    assert main(["refimages", "--check", "refs", "fig1-top"]) == 0
    assert "1 of 1 view identical" in capsys.readouterr().out
    assert main(["refimages", "--check", "refs", "fig2-top"]) == 1
    assert "differ or missing: fig2-top" in capsys.readouterr().out
    assert main(["refimages", "--check", "refs", "fig9"]) == 2
    assert tree(here) == ["refs/fig1-sheet.png", "refs/fig1-top.png"]


def test_refimages_sheets_are_what_render_writes(here, capsys):
    assert main(["refimages", "--write", "refs", "fig2-default", "fig2-top", "fig2-bottom"]) == 0
    assert main(["render", "fig2", "-o", "fig2.png"]) == 0
    assert main(["compare", "fig2.png", "refs/fig2-sheet.png"]) == 0


def test_refimages_without_a_folder_outside_a_checkout_is_bad_input(here, capsys, monkeypatch):
    monkeypatch.setattr("softraster.refimages.checkout_dir", lambda: None)
    assert main(["refimages", "--check"]) == 2
    assert "needs a folder here" in capsys.readouterr().err
    assert tree(here) == []


def test_every_subcommand_documents_the_output_rule_and_every_exit_status(capsys):
    parser = build_parser()
    for name in COMMANDS:
        with pytest.raises(SystemExit):
            parser.parse_args([name, "--help"])
        text = capsys.readouterr().out
        assert "exit status:" in text, name
        for status in ("0", "2", "130", "141", "143"):
            assert f"\n  {status} " in text, (name, status)
        assert "\noutputs: " in text, name


def test_version_and_a_closed_pipe(tmp_path):
    import softraster

    done = subprocess.run([sys.executable, "-m", "softraster", "--version"], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout == f"softraster {softraster.__version__}\n"
    # the reader of stdout went away before anything was written: exit 141, not a word on stderr
    # (no traceback, no "Exception ignored"); with '| head -1' the same happens whenever head
    # exits before the last write
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        done = subprocess.run([sys.executable, "-m", "softraster", "scenes"], stdout=write_end, stderr=subprocess.PIPE,
                              text=True, cwd=tmp_path)
    finally:
        os.close(write_end)
    assert (done.returncode, done.stderr) == (141, "")
    shell = f"'{sys.executable}' -m softraster scenes | head -1"
    done = subprocess.run(["bash", "-c", shell], capture_output=True, text=True, cwd=tmp_path)
    assert done.stdout.count("\n") == 1 and done.stderr == ""


# ---- scenes --show: a figure's exact setup as a scene file ----------------------------------

@pytest.mark.parametrize("view", [v for v in FIGURES if v != "fig4-roll"])  # the roll: the next test but one
def test_scenes_show_prints_a_scene_file_that_renders_the_same_pixels(here, capsys, view):
    assert main(["scenes", "--show", view]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"# {view}: ") and "[camera]" in text and "[light]" in text and "[[draw]]" in text
    (here / "v.toml").write_text(text)
    assert main(["render", "v.toml", "-o", "file.png", *SMALL]) == 0
    assert main(["render", view, "-o", "name.png", *SMALL]) == 0
    capsys.readouterr()
    assert main(["compare", "file.png", "name.png"]) == 0  # threshold 0: bit for bit
    assert_array_equal(load_image(here / "file.png"), render(figure_scene(view, width=160, height=90)).color)


def test_scenes_show_of_a_sheet_or_unknown_name_is_bad_input(capsys):
    assert main(["scenes", "--show", "fig3"]) == 2
    assert "fig3 is a sheet of fig3-lit-front" in capsys.readouterr().err
    assert main(["scenes", "--show", "fig9"]) == 2


def test_the_roll_is_written_as_one_grid_that_reads_back_to_the_figure(here, capsys):
    """Rendering 400 Armadillos twice would cost a minute here; equal scenes (every matrix,
    every array of the mesh, every setting) render equal frames, which the other views show."""
    from softraster.scenefile import load_scene_file

    assert main(["scenes", "--show", "fig4-roll"]) == 0
    text = capsys.readouterr().out
    assert text.count("[[draw]]") == 1 and "grid = { count = [20, 1, 20], spacing = [2.5, 0.0, 2.5] }" in text
    (here / "roll.toml").write_text(text)
    back, figure = load_scene_file(here / "roll.toml"), figure_scene("fig4-roll")
    assert len(back.draws) == len(figure.draws) == 400
    for a, b in zip(back.draws, figure.draws):
        assert a.shading == b.shading and np.array_equal(a.model2world, b.model2world)
    for field in ("positions", "colors", "normals", "indices"):
        assert_array_equal(getattr(back.draws[0].mesh, field), getattr(figure.draws[0].mesh, field))
    assert len({id(d.mesh) for d in back.draws}) == 1  # one mesh, loaded once
    for attr in ("world2camera", "projection_matrix", "clear_color"):
        assert_array_equal(getattr(back, attr), getattr(figure, attr))
    assert_array_equal(back.light.direction, figure.light.direction)
    assert (back.width, back.height, back.depth_test, back.cull_back_faces, back.srgb) == (1280, 720, True, True, True)


@pytest.mark.parametrize("command", ["render fig2-top -o a.png", "crosscheck fig2-top --no-report", "bench fig2-top",
                                     "explain fig2-top 3 4"])
def test_an_image_side_beyond_the_limit_is_refused_by_the_option(here, capsys, command):
    with pytest.raises(SystemExit) as info:
        main([*command.split(), "--width", "20000"])
    assert info.value.code == 2
    assert "argument --width: must be in 1..16384, got 20000" in capsys.readouterr().err  # not "Scene.width"
    assert tree(here) == []


@pytest.mark.parametrize("report", [".", "..", "./"])
def test_crosscheck_refuses_the_current_folder_as_its_report(here, capsys, top_image, report):
    save_png(here / "gpu.png", top_image)
    (here / REPORT_MARKER).write_text("")  # even one marked as a report: replacing it would remove the cwd
    assert main(["crosscheck", "fig2-top", *SMALL, "--against", "gpu.png", "--report", report]) == 2
    assert "is the current folder" in capsys.readouterr().err
    assert tree(here) == sorted(["gpu.png", REPORT_MARKER])


def test_crosscheck_report_in_a_relative_parent_path(here, capsys, top_image, monkeypatch):
    save_png(here / "gpu.png", top_image)
    (here / "sub").mkdir()
    args = ["crosscheck", "fig2-top", *SMALL, "--against", "../gpu.png", "--report", "../r"]
    monkeypatch.chdir(here / "sub")
    for _ in range(2):
        assert main(args) == 0
    assert (here / "r" / REPORT_MARKER).is_file() and (here / "r" / "index.html").is_file()
