"""`softraster render` and `softraster scenes`, and the image helpers behind them (softraster.images)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_array_equal
from PIL import Image

from softraster.cli import main
from softraster.figures import FIGURES, SHEETS, figure_scene
from softraster.images import DEPTH_FAR_GREY, contact_sheet, depth_to_png, save_png
from softraster.render import render

SMALL = ["--width", "160", "--height", "90"]


def png(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im).copy()


def files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture(scope="module")
def fig2_top():
    return render(figure_scene("fig2-top", width=160, height=90))


# ---- render ------------------------------------------------------------------------------


def test_render_writes_the_frame_of_softraster_render(tmp_path, capsys, fig2_top):
    out = tmp_path / "top.png"
    assert main(["render", "fig2-top", "-o", str(out), *SMALL]) == 0
    assert_array_equal(png(out), fig2_top.color)
    line = capsys.readouterr().out.strip()
    covered = int(fig2_top.covered.sum())
    assert line.startswith(f"fig2-top: 160x90, 1 draw, {figure_scene('fig2-top').draws[0].mesh.triangle_count:,} triangles, ")
    assert f"{covered:,} covered pixels" in line and "backend numpy" in line and str(out) in line
    assert "\n" not in line
    assert files(tmp_path) == ["top.png"]  # no temporary file left behind


def test_refuses_to_overwrite_without_force_exit_3(tmp_path, capsys, fig2_top):
    out = tmp_path / "top.png"
    out.write_bytes(b"precious")
    assert main(["render", "fig2-top", "-o", str(out), *SMALL]) == 3
    err = capsys.readouterr().err
    assert err == f"softraster render: not written: {out} exists; pass --force to replace it (nothing was written)\n"
    assert out.read_bytes() == b"precious"
    assert main(["render", "fig2-top", "-o", str(out), *SMALL, "--force"]) == 0
    assert_array_equal(png(out), fig2_top.color)


def test_an_existing_side_output_stops_everything_before_rendering(tmp_path, monkeypatch):
    (tmp_path / "d.png").write_bytes(b"keep")  # the depth picture --depth d.npy would write

    def must_not_render(*args, **kwargs):
        raise AssertionError("rendered although an output exists")

    monkeypatch.setattr(sys.modules["softraster.render"], "render", must_not_render)
    code = main(["render", "fig2-top", "-o", str(tmp_path / "a.png"), *SMALL, "--depth", str(tmp_path / "d.npy")])
    assert code == 3
    assert files(tmp_path) == ["d.png"] and (tmp_path / "d.png").read_bytes() == b"keep"


@pytest.mark.parametrize("scene", ["fig9-nothing", "no-such-file.toml"])
def test_a_bad_scene_exits_2_and_writes_nothing(tmp_path, capsys, scene):
    assert main(["render", scene, "-o", str(tmp_path / "out.png")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("softraster render: error: ") and err.count("\n") == 1
    assert files(tmp_path) == []


def test_an_invalid_scene_file_exits_2_naming_the_line(tmp_path, capsys):
    scene = tmp_path / "bad.toml"
    scene.write_text('[[mesh]]\nname = "c"\ncylinder = {}\n\n[[draw]]\nmesh = "c"\nshadng = "lit"\n')
    assert main(["render", str(scene), "-o", str(tmp_path / "out.png")]) == 2
    err = capsys.readouterr().err
    assert f"{scene}:7: [[draw]] #1: unknown key 'shadng' (did you mean 'shading'?)" in err
    assert files(tmp_path) == ["bad.toml"]


def test_a_failing_render_writes_no_output(tmp_path, monkeypatch, capsys):
    def fail(*args, **kwargs):
        raise ValueError("the pipeline broke")

    monkeypatch.setattr(sys.modules["softraster.render"], "render", fail)
    out = tmp_path / "a.png"
    assert main(["render", "fig2-top", "-o", str(out), *SMALL, "--depth", str(tmp_path / "d.npy")]) == 2
    assert "the pipeline broke" in capsys.readouterr().err
    assert files(tmp_path) == []


def test_depth_and_linear_outputs(tmp_path, fig2_top):
    out, depth, linear = tmp_path / "a.png", tmp_path / "a-depth.npy", tmp_path / "a-linear.npy"
    args = ["render", "fig2-top", "-o", str(out), *SMALL, "--depth", str(depth), "--linear", str(linear)]
    assert main(args) == 0
    assert files(tmp_path) == ["a-depth.npy", "a-depth.png", "a-linear.npy", "a.png"]
    d, lin = np.load(depth), np.load(linear)
    assert d.dtype == lin.dtype == np.float32 and d.shape == (90, 160) and lin.shape == (90, 160, 3)
    assert_array_equal(d, fig2_top.depth)
    assert_array_equal(lin, fig2_top.linear)
    picture = png(tmp_path / "a-depth.png")
    assert picture.dtype == np.uint8 and picture.shape == (90, 160)  # grayscale
    assert_array_equal(picture, depth_to_png(fig2_top.depth, fig2_top.covered))


def test_side_outputs_need_npy_names_and_a_single_view(tmp_path, capsys):
    assert main(["render", "fig2-top", "-o", str(tmp_path / "a.png"), "--depth", str(tmp_path / "d.png")]) == 2
    assert ".npy" in capsys.readouterr().err
    assert main(["render", "fig2", "-o", str(tmp_path / "a.png"), "--linear", str(tmp_path / "l.npy")]) == 2
    assert "single view" in capsys.readouterr().err
    assert main(["render", "fig2-top", "-o", str(tmp_path / "a.jpg")]) == 2
    assert files(tmp_path) == []


def test_shading_override(tmp_path):
    # figure 1 is figure 2's top view with the normals shader
    out = tmp_path / "n.png"
    assert main(["render", "fig2-top", "-o", str(out), *SMALL, "--shading", "normals"]) == 0
    assert_array_equal(png(out), render(figure_scene("fig1-top", width=160, height=90)).color)


def test_soup_and_indexed_give_the_same_image(tmp_path, fig2_top):
    out = tmp_path / "soup.png"
    assert main(["render", "fig2-top", "-o", str(out), *SMALL, "--mode", "soup"]) == 0
    assert_array_equal(png(out), fig2_top.color)


def test_a_sheet_is_the_contact_sheet_of_its_views(tmp_path, capsys):
    out = tmp_path / "fig2.png"
    assert main(["render", "fig2", "-o", str(out), "--width", "64", "--height", "36"]) == 0
    views = SHEETS["fig2"][0]
    want = contact_sheet([render(figure_scene(v, width=64, height=36)).color for v in views], rows=1, labels=views)
    assert_array_equal(png(out), want)
    assert "fig2: 64x36 x 3 views" in capsys.readouterr().out


def test_render_a_scene_file_with_relative_paths(tmp_path, monkeypatch):
    folder = tmp_path / "scenes"
    folder.mkdir()
    (folder / "s.toml").write_text(
        '[scene]\nwidth = 80\nheight = 40\n[camera]\ntheta_degrees = 60\nradius = 20\n'
        '[[mesh]]\nname = "c"\ncylinder = { subdivs = 128, color = [0.4, 0.4, 0.4], '
        "pre_transform = [{ scale = [8, 2, 2] }, { rotate_z = 90 }] }\n"
        '[[draw]]\nmesh = "c"\n'
    )  # figure 2's top view, written out
    monkeypatch.chdir(tmp_path)
    assert main(["render", "scenes/s.toml", "-o", "s.png", "--width", "160", "--height", "90"]) == 0
    assert_array_equal(png(tmp_path / "s.png"), render(figure_scene("fig2-top", width=160, height=90)).color)


def test_progress_bar(tmp_path, capsys):
    assert main(["render", "fig2-top", "-o", str(tmp_path / "a.png"), *SMALL, "--progress"]) == 0
    err = capsys.readouterr().err
    assert err.startswith("\r[") and "] 1/1 draws " in err and err.endswith(" s\n")
    assert main(["render", "fig2-top", "-o", str(tmp_path / "b.png"), *SMALL]) == 0
    assert capsys.readouterr().err == ""  # not a terminal: no bar by default


def test_an_unavailable_backend_exits_2_before_writing(tmp_path, capsys, monkeypatch):
    from softraster import backends

    monkeypatch.setitem(backends.BACKENDS, "numba", "softraster.backends.no_such_backend_module")
    assert main(["render", "fig2-top", "-o", str(tmp_path / "a.png"), *SMALL, "--backend", "numba"]) == 2
    assert "backend 'numba' is not available" in capsys.readouterr().err
    assert files(tmp_path) == []


@pytest.mark.parametrize("command", ["render", "scenes"])
def test_help(command, capsys):
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    assert "examples:" in text and f"softraster {command}" in text


# ---- scenes ------------------------------------------------------------------------------


def test_scenes_lists_every_figure_and_sheet(capsys):
    assert main(["scenes"]) == 0
    out = capsys.readouterr().out
    for name, description in FIGURES.items():
        assert any(line.split()[:1] == [name] and description in line for line in out.splitlines()), name
    for name in SHEETS:
        assert any(line.split()[:1] == [name] for line in out.splitlines()), name


def test_scenes_schema(capsys):
    assert main(["scenes", "--schema"]) == 0
    out = capsys.readouterr().out
    assert "[[draw]]" in out and "model2world = C @ B @ A" in out


def test_scenes_names(capsys):
    assert main(["scenes", "--names"]) == 0
    assert capsys.readouterr().out.split() == list(FIGURES)


# ---- softraster.images -------------------------------------------------------------------


def test_depth_to_png_is_normalised_over_covered_pixels():
    depth = np.array([[0.5, 0.75, 1.0], [0.9, 0.2, 1.0]], np.float32)
    covered = np.array([[True, True, False], [True, False, False]])
    got = depth_to_png(depth, covered)
    # nearest covered (0.5) -> 255, farthest covered (0.9) -> DEPTH_FAR_GREY, uncovered -> 0
    mid = np.rint(DEPTH_FAR_GREY + (0.9 - 0.75) / (0.9 - 0.5) * (255 - DEPTH_FAR_GREY))
    assert_array_equal(got, np.array([[255, mid, 0], [DEPTH_FAR_GREY, 0, 0]], np.uint8))
    assert_array_equal(depth_to_png(depth, np.zeros_like(covered)), np.zeros((2, 3), np.uint8))
    flat = depth_to_png(np.full((2, 2), 0.3), np.array([[True, False], [False, True]]))
    assert_array_equal(flat, [[255, 0], [0, 255]])


def test_contact_sheet_layout():
    a = np.full((3, 4, 3), 10, np.uint8)
    b = np.full((2, 5, 3), 20, np.uint8)
    c = np.full((3, 2), 30, np.uint8)  # grayscale is accepted
    sheet = contact_sheet([a, b, c], rows=2, gap=1, background=(0, 0, 0))
    # 2 columns of cells 3 x 5, no label strips: width 1 + 2 * 6, height 1 + 2 * 4
    assert sheet.shape == (9, 13, 3) and sheet.dtype == np.uint8
    assert_array_equal(sheet[1:4, 1:5], a)
    assert_array_equal(sheet[1:3, 7:12], b)
    assert_array_equal(sheet[5:8, 1:3], np.full((3, 2, 3), 30))
    assert (sheet[0] == 0).all() and (sheet[3, 7:12] == 0).all()  # gap, and b's cell below it
    labelled = contact_sheet([a, b], rows=1, labels=["a", "b"])
    assert labelled.shape[0] > 3 + 8 and labelled.max() > 30  # a strip with light text above
    with pytest.raises(ValueError, match="rows"):
        contact_sheet([a], rows=2)
    with pytest.raises(ValueError, match="labels"):
        contact_sheet([a, b], labels=["only one"])


def test_save_png_round_trip_and_refusal(tmp_path):
    img = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    path = save_png(tmp_path / "x.png", img)
    assert_array_equal(png(path), img)
    with pytest.raises(FileExistsError):
        save_png(path, img[::-1].copy())
    assert_array_equal(png(path), img)
    save_png(path, img[:, :, 0], overwrite=True)
    assert_array_equal(png(path), img[:, :, 0])
    with pytest.raises(ValueError, match="uint8"):
        save_png(tmp_path / "y.png", img.astype(np.float32))
    assert files(tmp_path) == ["x.png"]
