"""The tolerance model and the cross-check: tight, sound against llvmpipe, and catching real errors."""

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import softraster as sr
from softraster import vmlib
from softraster.cli import main
from softraster.crosscheck import CLASSES, UNEXPLAINED, classify, crosscheck, write_report
from softraster.figures import figure_scene
from softraster.testing import strategies as sst
from softraster.testing.reference import assert_matches_reference
from softraster.tolerance import compute_tolerance

SMALL = dict(width=320, height=180)


def _scene(name, **size):
    return figure_scene(name, **(size or SMALL))


def _wrong_normal_matrix(monkeypatch):
    """Plant the classic bug: the normal matrix taken as M3 instead of its inverse transpose."""
    monkeypatch.setattr(sr.Draw, "normal_matrix", lambda self: vmlib.mat44_to_mat33(self.model2world))


def _squashed_cylinder_scene(**size):
    """The lit cylinder under a non-uniform scale, where M3 and its inverse transpose differ."""
    base = _scene("fig2-top", **size)
    m = vmlib.make_rotation_y(0.7) @ vmlib.make_scaling(1.0, 0.3, 2.0)
    return base.replace(draws=[sr.Draw(base.draws[0].mesh, m)])


# ---- the model on its own -----------------------------------------------------------------


@pytest.mark.parametrize("name", ["fig1-top", "fig2-default", "fig2-bottom", "fig3-lit-front", "fig3-normals-back"])
def test_reference_is_admitted_and_exact_pixels_admit_at_most_one(name):
    scene = _scene(name)
    frame = sr.render(scene)
    tol = compute_tolerance(scene)
    assert tol.admits(frame.color).all()
    exact = tol.reason == 0
    spread = tol.upper.astype(int) - tol.lower.astype(int)
    assert spread[exact].max() <= 2  # an exact pixel admits its code +-1, nothing more
    lower_gap = frame.color.astype(int) - tol.lower
    upper_gap = tol.upper - frame.color.astype(int)
    assert lower_gap[exact].max() <= 1 and upper_gap[exact].max() <= 1


def test_cleared_pixels_admit_only_the_clear_colour_pm1():
    scene = _scene("fig2-top")
    frame = sr.render(scene)
    tol = compute_tolerance(scene)
    far = ~frame.covered
    far[1:-1, 1:-1] &= ~(frame.covered[:-2, 1:-1] | frame.covered[2:, 1:-1] | frame.covered[1:-1, :-2] | frame.covered[1:-1, 2:])
    assert tol.lower[far].min() >= 123 and tol.upper[far].max() <= 125  # 0.2 encodes to 123.55...


def test_classify_orders_explanations():
    ref = np.full((1, 4, 3), 100, np.uint8)
    other = ref.copy()
    other[0, 1] = 101  # off by one on an exact pixel
    other[0, 2] = 140  # far off, but the pixel is near an edge and 140 is admissible
    other[0, 3] = 160  # outside everything
    tol = compute_tolerance(sr.Scene([], width=4, height=1))
    tol.lower[:] = 99
    tol.upper[:] = 101
    tol.reason[0, 2] = 1
    tol.upper[0, 2] = 150
    classes = classify(ref, other, tol)
    assert [CLASSES[c] for c in classes[0]] == ["equal", "rounding", "edge", "unexplained"]


# ---- planted errors are caught (the 'GPU' here is the reference with the bug put in) -----


def test_missing_srgb_encode_is_unexplained():
    scene = _scene("fig2-default")
    bad = sr.render(scene.replace(srgb=False)).color
    assert crosscheck(scene, bad).unexplained > 0


def test_half_pixel_shift_is_unexplained():
    scene = _scene("fig2-default")
    shift = vmlib.make_translation((1.0 / scene.width, 0.0, 0.0)) @ scene.projection_matrix  # half a pixel in x
    bad = sr.render(scene.replace(projection=shift)).color
    result = crosscheck(scene, bad)
    assert result.unexplained > 0
    # the silhouette moved: some unexplained pixels are where coverage changed
    moved = sr.render(scene.replace(projection=shift))
    assert np.any((sr.render(scene).covered != moved.covered)[result.classes == UNEXPLAINED])


def test_wrong_normal_matrix_is_unexplained(monkeypatch):
    scene = _squashed_cylinder_scene()
    with monkeypatch.context() as m:
        _wrong_normal_matrix(m)
        bad = sr.render(scene).color
    assert crosscheck(scene, bad).unexplained > 100


def test_assert_matches_reference_reports(tmp_path):
    scene = _scene("fig2-bottom")
    good = sr.render(scene).color
    # (in a pytest session each check of one test needs its own name: it names the stored reference)
    assert assert_matches_reference(good, scene, name="good").ok
    bad = sr.render(scene.replace(srgb=False)).color
    with pytest.raises(AssertionError, match=r"unexplained [1-9][\d,]*.*\n(likely cause: .*\n)?report: .*index.html"):
        assert_matches_reference(bad, scene, report_dir=tmp_path / "r", name="bad")
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    assert report["ok"] is False and report["counts"]["unexplained"] > 0
    assert (tmp_path / "r" / "classes.png").exists()


def test_cli_crosscheck_against_an_image(tmp_path):
    from softraster.images import save_png

    scene = _scene("fig2-top")
    save_png(tmp_path / "good.png", sr.render(scene).color)
    save_png(tmp_path / "bad.png", sr.render(scene.replace(srgb=False)).color)
    save_png(tmp_path / "small.png", np.zeros((10, 10, 3), np.uint8))
    args = ["crosscheck", "fig2-top", "--width", "320", "--height", "180"]
    assert main(args + ["--against", str(tmp_path / "good.png"), "--report", str(tmp_path / "g")]) == 0
    assert main(args + ["--against", str(tmp_path / "bad.png"), "--report", str(tmp_path / "b")]) == 1
    assert "FAIL" in (tmp_path / "b" / "index.html").read_text()
    assert main(args + ["--against", str(tmp_path / "small.png"), "--no-report"]) == 2
    assert main(args + ["--against", str(tmp_path / "missing.png"), "--no-report"]) == 2
    # the next run replaces softraster's own report (tests/test_cli_outputs.py: the rule in full)
    assert "OK" in (tmp_path / "g" / "index.html").read_text()
    assert main(args + ["--against", str(tmp_path / "bad.png"), "--report", str(tmp_path / "g")]) == 1
    assert "FAIL" in (tmp_path / "g" / "index.html").read_text()


# ---- against a real OpenGL: llvmpipe here, the GPU's driver elsewhere -----------------------

FIGURES_1_TO_3 = ["fig1-top", "fig2-default", "fig2-top", "fig2-bottom", "fig3-lit-front", "fig3-lit-three-quarter",
                  "fig3-lit-back", "fig3-normals-front", "fig3-normals-three-quarter", "fig3-normals-back"]


@pytest.mark.gl
@pytest.mark.parametrize("name", FIGURES_1_TO_3)
def test_figures_against_gl_have_no_unexplained_pixels_and_a_tight_tolerance(gl_ctx, name):
    scene = figure_scene(name)
    gl = sr.render(scene, "gl", ctx=gl_ctx)
    result = crosscheck(scene, gl.color, other_name=gl.renderer)
    print(f"\n{name} vs {gl.renderer}: {result.summary()}")
    assert result.unexplained == 0, result.summary()
    assert result.loose_fraction() < 0.02


@pytest.mark.gl
@pytest.mark.slow
def test_roll_against_gl_has_no_unexplained_pixels(gl_ctx):
    scene = figure_scene("fig4-roll")
    gl = sr.render(scene, "gl", ctx=gl_ctx)
    result = crosscheck(scene, gl.color, other_name=gl.renderer)
    print(f"\nfig4-roll vs {gl.renderer}: {result.summary()}")
    assert result.unexplained == 0, result.summary()


@st.composite
def wild_scenes(draw):
    """Random triangles inside, across and beyond the viewport and the near plane, random
    cameras (some inside the geometry), every GL state."""
    width, height = draw(st.sampled_from([(96, 64), (64, 64), (57, 43)]))
    n = draw(st.integers(1, 3))
    draws = [sr.Draw(draw(sst.meshes(max_triangles=6, extent=draw(st.sampled_from([0.5, 2.0, 6.0])))),
                     draw(sst.affine_transforms(max_translation=1.0)), draw(st.sampled_from(["lit", "normals"])))
             for _ in range(n)]
    return sr.Scene(draws, width=width, height=height, camera=draw(sst.orbit_cameras(min_radius=0.3, max_radius=12.0)),
                    light=draw(sst.directional_lights()), clear_color=(0.2, 0.2, 0.2),
                    depth_test=draw(st.booleans()), cull_back_faces=draw(st.booleans()), srgb=draw(st.booleans()))


@pytest.mark.gl
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(scene=wild_scenes())
def test_random_scenes_against_gl_have_no_unexplained_pixels(gl_ctx, scene):
    gl = sr.render(scene, "gl", ctx=gl_ctx)
    result = crosscheck(scene, gl.color, other_name=gl.renderer)
    assert result.unexplained == 0, result.summary()


@pytest.mark.gl
def test_planted_errors_in_gl_are_caught(gl_ctx, monkeypatch):
    scene = _squashed_cylinder_scene(width=640, height=360)
    with monkeypatch.context() as m:
        _wrong_normal_matrix(m)
        wrong_n = sr.render(scene, "gl", ctx=gl_ctx).color
    assert crosscheck(scene, wrong_n).unexplained > 100
    no_srgb = sr.render(scene.replace(srgb=False), "gl", ctx=gl_ctx).color
    assert crosscheck(scene, no_srgb).unexplained > 100
    shift = vmlib.make_translation((1.0 / scene.width, 0.0, 0.0)) @ scene.projection_matrix
    shifted = sr.render(scene.replace(projection=shift), "gl", ctx=gl_ctx).color
    assert crosscheck(scene, shifted).unexplained > 0
    # and the correct GL image of the same scene passes
    assert crosscheck(scene, sr.render(scene, "gl", ctx=gl_ctx).color).ok


@pytest.mark.gl
def test_cli_crosscheck_against_gl(tmp_path):
    assert main(["crosscheck", "fig2", "--width", "320", "--height", "180", "--report", str(tmp_path / "r")]) == 0
    for view in ("fig2-default", "fig2-top", "fig2-bottom"):
        report = json.loads((tmp_path / "r" / view / "report.json").read_text())
        assert report["ok"] is True and report["reference"] == "softraster numba" and report["other"]


@pytest.mark.gl
def test_cli_crosscheck_by_the_definition(tmp_path, capsys):
    """--backend numpy: the reference and its bounds by the NumPy definition, the same verdict."""
    verdicts = {}
    for backend in ("numba", "numpy"):
        folder = tmp_path / backend
        assert main(["crosscheck", "fig2-top", "--width", "160", "--height", "90", "--backend", backend,
                     "--report", str(folder)]) == 0
        report = json.loads((folder / "report.json").read_text())
        assert report.pop("reference") == f"softraster {backend}"
        report["diagnosis"].pop("seconds")
        verdicts[backend] = report
    assert verdicts["numba"] == verdicts["numpy"]
    with pytest.raises(SystemExit) as exit_:
        main(["crosscheck", "fig2-top", "--backend", "gl", "--no-report"])
    assert exit_.value.code == 2 and "--backend" in capsys.readouterr().err


def test_report_is_written_atomically_and_refuses_to_overwrite(tmp_path):
    scene = _scene("fig2-bottom")
    result = crosscheck(scene, sr.render(scene).color)
    index = write_report(result, tmp_path / "r")
    assert index.exists()
    with pytest.raises(FileExistsError):
        write_report(result, tmp_path / "r")
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == [
        "classes.png", "difference.png", "index.html", "other.png", "reference.png", "report.json"]


def test_render_can_attach_the_tolerance_to_the_frame():
    scene = _scene("fig2-bottom")
    frame = sr.render(scene, tolerance=True)
    assert frame.tolerance.subpixel_bits == 8 and frame.tolerance.lower.shape == frame.color.shape
    assert frame.tolerance.admits(frame.color).all()
    assert sr.render(scene, tolerance=4).tolerance.subpixel_bits == 4
    assert sr.render(scene).tolerance is None
