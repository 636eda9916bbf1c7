"""The diagnosis names the mistake planted in an image or a GL render, and none in a correct one.

Program mistakes are planted in GL renders by means of their own (a monkeypatched upload,
state or shader, or a scene the test builds), so each test checks the registry's edit
against an independent implementation of the same mistake on llvmpipe.
"""

import json
import sys

import numpy as np
import pytest
from PIL import Image

import softraster as sr
from softraster import vmlib
from softraster.backends import gl_backend
from softraster.cli import main
from softraster.crosscheck import crosscheck
from softraster.diagnose import MISTAKES, REPORT_LEFTOVER, ImageFacts, diagnose, load_image_with_facts
from softraster.figures import figure_cylinder, figure_scene
from softraster.mesh import SimpleMeshData, make_cylinder, to_indexed
from softraster.pipeline import output

SMALL = dict(width=320, height=180)
TOP = sr.OrbitCamera(0.0, np.pi / 3, 20.0)


def _gl(scene, ctx):
    return sr.render(scene, "gl", ctx=ctx).color


def _gl_patched(scene, ctx, monkeypatch, target, name, value):
    """The GL render of ``scene`` with ``target.name`` replaced by ``value`` (a planted mistake) meanwhile."""
    with monkeypatch.context() as m:
        m.setattr(target, name, value)
        return _gl(scene, ctx)


def _diagnosis(scene, image, facts=None):
    result = crosscheck(scene, image)
    assert result.unexplained > 0  # the planted mistake is visible
    return diagnose(scene, result, facts)


def _top(scene, image, facts=None) -> str:
    d = _diagnosis(scene, image, facts)
    assert d.likely, d.lines()
    top = d.likely[0]
    if top.leftover is not None:
        assert top.leftover <= REPORT_LEFTOVER * d.unexplained
    return top.mistake.name


def _cylinder_scene(mesh=None, model=None, camera=TOP, **kw):
    mesh = to_indexed(figure_cylinder()) if mesh is None else mesh
    return sr.Scene([sr.Draw(mesh, vmlib.identity() if model is None else model)], camera=camera, **SMALL, **kw)


def _squashed():
    """A non-uniformly scaled, rotated cylinder: the normal matrix variants all differ."""
    return _cylinder_scene(model=vmlib.make_rotation_y(0.7) @ vmlib.make_scaling(1.0, 0.3, 2.0))


@pytest.fixture(scope="module")
def fig2(gl_ctx):
    """fig2-top (320 x 180) and its GL render."""
    scene = figure_scene("fig2-top", **SMALL)
    return scene, _gl(scene, gl_ctx)


# ---- correct images -----------------------------------------------------------------------


@pytest.mark.gl
@pytest.mark.parametrize("name", ["fig1-top", "fig2-top", "fig3-lit-three-quarter"])
def test_correct_images_name_no_mistake(gl_ctx, name):
    scene = figure_scene(name, **SMALL)
    for image in (sr.render(scene).color, _gl(scene, gl_ctx)):
        result = crosscheck(scene, image)
        assert result.ok
        d = diagnose(scene, result, ImageFacts("PNG"))
        assert d.likely == [] and d.lines() == []


def test_no_known_mistake_is_said_when_none_fits():
    scene = figure_scene("fig2-top", **SMALL)
    image = sr.render(scene).color.copy()
    image[40:60, 100:140] = (255, 0, 255)  # paint a patch: no registered mistake does that
    d = _diagnosis(scene, image)
    assert d.likely == []
    assert d.lines() == ["no known mistake explains the differences (tested: 8 image mistakes, 25 pairs of them, "
                         "11 program mistakes that apply here)"]


@pytest.mark.parametrize("painted, reported", [(20, True), (80, False)])
def test_a_mistake_is_reported_only_when_it_leaves_at_most_1_percent(painted, reported):
    scene = figure_scene("fig2-top", **SMALL)
    image = np.ascontiguousarray(sr.render(scene).color[::-1])
    image[:4, :painted // 4] = (255, 0, 255)  # no admissible value anywhere: unexplained however flipped
    d = _diagnosis(scene, image)
    flipped = next(f for f in d.tested if f.mistake.name == "rows-flipped")
    assert flipped.leftover == painted and d.unexplained > 4000
    assert flipped.share(d.unexplained) == 1 - painted / d.unexplained
    assert (d.likely[:1] == [flipped]) == reported == (painted <= REPORT_LEFTOVER * d.unexplained)


# ---- whole-image mistakes -----------------------------------------------------------------


@pytest.mark.gl
@pytest.mark.parametrize("mistakes, plant", [
    ("rows-flipped+bgr", lambda im: im[::-1, :, ::-1]),  # glReadPixels(GL_BGR), not flipped
    ("shifted-right+shifted-down", lambda im: np.pad(im, ((1, 0), (1, 0), (0, 0)), mode="edge")[:-1, :-1]),
])
def test_two_image_mistakes_at_once_are_named(fig2, mistakes, plant):
    scene, image = fig2
    d = _diagnosis(scene, np.ascontiguousarray(plant(image)))
    assert d.likely[0].mistake.name == mistakes and not d.programs_tested
    assert all(f.leftover > REPORT_LEFTOVER * d.unexplained for f in d.tested if "+" not in f.mistake.name)


@pytest.mark.gl
@pytest.mark.parametrize("mistake, plant", [
    ("rows-flipped", lambda im: im[::-1]),
    ("bgr", lambda im: im[:, :, ::-1]),
    ("srgb-twice", lambda im: np.floor(output.linear_to_srgb(im / 255.0) * 255 + 0.5).astype(np.uint8)),
])
def test_image_mistakes_are_named(fig2, mistake, plant):
    scene, image = fig2
    assert _top(scene, np.ascontiguousarray(plant(image))) == mistake


@pytest.mark.gl
@pytest.mark.parametrize("where, dx, dy", [("right", 1, 0), ("left", -1, 0), ("down", 0, 1), ("up", 0, -1)])
def test_one_pixel_shifts_are_named_with_their_direction(fig2, where, dx, dy):
    scene, image = fig2
    shifted = np.roll(image, (dy, dx), axis=(0, 1))
    if dx:  # what comes in at the border is the clear colour, as a shifted viewport leaves it
        shifted[:, 0 if dx > 0 else -1] = image[0, 0]
    else:
        shifted[0 if dy > 0 else -1] = image[0, 0]
    assert _top(scene, shifted) == f"shifted-{where}"


@pytest.mark.gl
def test_missing_srgb_encode_is_named(gl_ctx):
    scene = figure_scene("fig2-top", **SMALL)
    linear = _gl(scene.replace(srgb=False), gl_ctx)  # GL_FRAMEBUFFER_SRGB off: linear codes
    assert _top(scene, linear) == "srgb-missing"


@pytest.mark.gl
def test_jpeg_is_named_and_warned_of(fig2, tmp_path):
    scene, image = fig2
    path = tmp_path / "gpu.jpg"
    Image.fromarray(image).save(path, quality=90)
    d = _diagnosis(scene, *load_image_with_facts(path))
    assert d.likely[0].mistake.name == "lossy-file"
    assert d.lines()[0].startswith("likely cause: the image is stored in a lossy format (JPEG)")
    assert "compression artefacts show as unexplained pixels" in d.lines()[0]


@pytest.mark.gl
def test_non_opaque_alpha_is_named_and_warned_of(fig2, tmp_path):
    scene, image = fig2
    alpha = np.where(sr.render(scene).covered, 255, 0).astype(np.uint8)
    alpha[:, :40] = 128
    premultiplied = np.floor(image * (alpha[:, :, None] / 255.0) + 0.5).astype(np.uint8)
    path = tmp_path / "gpu.png"
    Image.fromarray(np.dstack([premultiplied, alpha])).save(path)
    d = _diagnosis(scene, *load_image_with_facts(path))
    assert [f.mistake.name for f in d.likely] == ["alpha-premultiplied", "alpha-not-opaque"]
    assert d.lines()[1].startswith(f"warning: the image's alpha channel is not opaque ({(alpha < 255).sum():,} pixels")


def test_load_image_with_facts_of_png_and_npy(tmp_path):
    from softraster.compare import load_image

    rgb = np.arange(60, dtype=np.uint8).reshape(4, 5, 3)
    Image.fromarray(rgb).save(tmp_path / "a.png")
    pixels, facts = load_image_with_facts(tmp_path / "a.png")
    assert facts.format == "PNG" and facts.alpha is None and np.array_equal(pixels, rgb)
    rgba = np.dstack([rgb, np.full((4, 5), 7, np.uint8)])
    np.save(tmp_path / "b.npy", rgba)
    pixels, facts = load_image_with_facts(tmp_path / "b.npy")
    assert facts.format == "NPY" and np.array_equal(facts.alpha, np.full((4, 5), 7)) and np.array_equal(pixels, rgb)
    # the pixels are load_image's, alpha dropped, for every mode that carries alpha or transparency
    Image.fromarray(rgba).save(tmp_path / "c.png")
    Image.fromarray(rgba).convert("LA").save(tmp_path / "d.png")
    palette = Image.fromarray(rgb).quantize(8)
    palette.save(tmp_path / "e.png", transparency=0)
    for name, fmt in (("c.png", "PNG"), ("d.png", "PNG"), ("e.png", "PNG")):
        pixels, facts = load_image_with_facts(tmp_path / name)
        assert facts.format == fmt and facts.alpha is not None
        assert pixels.flags.c_contiguous and np.array_equal(pixels, load_image(tmp_path / name))


# ---- program mistakes, planted in GL renders ----------------------------------------------


@pytest.mark.gl
@pytest.mark.parametrize("mistake, wrong", [
    ("normal-matrix-no-inverse", lambda d: vmlib.mat44_to_mat33(d.model2world)),
    ("normal-matrix-transpose-only", lambda d: vmlib.mat44_to_mat33(d.model2world).T.copy()),
])
def test_wrong_normal_matrices_are_named(gl_ctx, monkeypatch, mistake, wrong):
    scene = _squashed()
    image = _gl_patched(scene, gl_ctx, monkeypatch, sr.Draw, "normal_matrix", wrong)
    assert _top(scene, image) == mistake


@pytest.mark.gl
def test_normals_in_camera_space_are_named(gl_ctx, monkeypatch):
    scene = _squashed()
    image = _gl_patched(scene, gl_ctx, monkeypatch, sr.Draw, "normal_matrix",
                        lambda d: vmlib.normal_matrix(scene.world2camera @ d.model2world))
    assert _top(scene, image) == "normals-in-camera-space"


@pytest.mark.gl
def test_gamma_in_the_shader_on_an_srgb_framebuffer_is_named(fig2, gl_ctx, monkeypatch):
    scene, _ = fig2
    source = gl_backend.asset("shaders/default.frag").read_text()
    gamma = source.replace("* v2fColor;", "* v2fColor;\n\toColor = pow(oColor, vec3(1.0 / 2.2));")
    assert gamma != source
    image = _gl_patched(scene, gl_ctx, monkeypatch, gl_backend, "fragment_source", lambda *a: gamma)
    assert _top(scene, image) == "shader-gamma"


@pytest.mark.gl
def test_normals_not_renormalised_are_named(gl_ctx, monkeypatch):
    # a coarse cylinder: interpolated normals fall well short of unit length
    scene = _cylinder_scene(make_cylinder(True, 6, (0.4, 0.4, 0.4), vmlib.make_rotation_z(np.pi / 2) @ vmlib.make_scaling(8, 2, 2)))
    source = gl_backend.asset("shaders/default.frag").read_text()
    assert "vec3 normal = normalize(v2fNormal);" in source
    image = _gl_patched(scene, gl_ctx, monkeypatch, gl_backend, "fragment_source",
                        lambda *a: source.replace("normalize(v2fNormal)", "v2fNormal"))
    assert _top(scene, image) == "normals-not-renormalized"


@pytest.mark.gl
@pytest.mark.parametrize("mistake, direction", [
    ("light-not-normalized", lambda s: (-1.0, 1.0, 0.5)),
    ("light-negated", lambda s: -s.light.direction),
    ("light-in-camera-space", lambda s: vmlib.mat44_to_mat33(s.world2camera) @ s.light.direction),
])
def test_light_mistakes_are_named(gl_ctx, monkeypatch, mistake, direction):
    scene = _cylinder_scene()
    uploaded = np.asarray(direction(scene), np.float32)
    real_set = gl_backend._set
    image = _gl_patched(scene, gl_ctx, monkeypatch, gl_backend, "_set",
                        lambda p, name, v: real_set(p, name, uploaded if name == "uLightDir" else v))
    assert _top(scene, image) == mistake


@pytest.mark.gl
def test_untransposed_matrices_are_named(gl_ctx, monkeypatch):
    scene = _squashed()
    real_set = gl_backend._set
    # the backend uploads M.T's bytes (transpose=GL_TRUE): undo it
    image = _gl_patched(scene, gl_ctx, monkeypatch, gl_backend, "_set",
                        lambda p, name, v: real_set(p, name, v.T if name.endswith(("World", "Matrix")) else v))
    assert _top(scene, image) == "matrices-not-transposed"


def _open_tube():
    """An uncapped cylinder seen from above: its inside shows through the opening."""
    return make_cylinder(False, 32, (0.4, 0.4, 0.4), vmlib.make_rotation_z(np.pi / 2) @ vmlib.make_scaling(8, 2, 2))


@pytest.mark.gl
def test_culling_off_is_named(gl_ctx):
    scene = _cylinder_scene(_open_tube())
    assert _top(scene, _gl(scene.replace(cull_back_faces=False), gl_ctx)) == "culling-off"


@pytest.mark.gl
@pytest.mark.parametrize("indexed", [False, True])
def test_front_faces_culled_or_winding_reversed_is_named(gl_ctx, indexed):
    tube = _open_tube()
    p, c, n = (a.reshape(-1, 3, 3)[:, ::-1].reshape(-1, 3) for a in (tube.positions, tube.colors, tube.normals))
    cw = SimpleMeshData(p, c, n)  # every triangle wound clockwise
    scene = _cylinder_scene(to_indexed(tube) if indexed else tube)
    assert _top(scene, _gl(_cylinder_scene(to_indexed(cw) if indexed else cw), gl_ctx)) == "back-faces-drawn"


def _two_cylinders():
    """A near cylinder drawn before a far one that it partly hides."""
    mesh = to_indexed(figure_cylinder())
    draws = [sr.Draw(mesh, vmlib.make_translation((-1.0, 0.0, 3.0))), sr.Draw(mesh, vmlib.make_translation((1.5, 0.0, -3.0)))]
    return sr.Scene(draws, camera=sr.OrbitCamera(0.0, 0.3, 16.0), **SMALL)


@pytest.mark.gl
def test_depth_test_off_is_named(gl_ctx):
    scene = _two_cylinders()
    assert _top(scene, _gl(scene.replace(depth_test=False), gl_ctx)) == "depth-test-off"


@pytest.mark.gl
def test_depth_func_greater_is_named(gl_ctx, monkeypatch):
    scene = _two_cylinders()
    real_state = gl_backend._set_state

    def greater(ctx, s, srgb_encode):
        real_state(ctx, s, srgb_encode)
        ctx.depth_func = ">"

    image = _gl_patched(scene, gl_ctx, monkeypatch, gl_backend, "_set_state", greater)
    assert _top(scene, image) == "depth-hides-everything"
    assert "GL_GREATER" in MISTAKES["depth-hides-everything"].cause


@pytest.mark.gl
def test_depth_not_cleared_is_named(gl_ctx, monkeypatch):
    scene = _two_cylinders()
    real_draw_all = gl_backend._draw_all

    def second_frame(s, *args, **kw):  # a frame, then the next one with only the colour cleared
        real_draw_all(s, *args, **kw)
        fbo = gl_ctx.fbo
        fbo.depth_mask = False  # glClear honours the depth mask: GL_COLOR_BUFFER_BIT alone
        fbo.clear(*(float(c) for c in s.clear_color), 1.0)
        fbo.depth_mask = True
        real_draw_all(s, *args, **kw)

    image = _gl_patched(scene, gl_ctx, monkeypatch, gl_backend, "_draw_all", second_frame)
    assert _top(scene, image) == "depth-hides-everything"


@pytest.mark.gl
def test_inverted_aspect_is_named(gl_ctx):
    scene = _cylinder_scene()
    wrong = scene.replace(projection=vmlib.make_perspective_projection(np.radians(60.0), 180 / 320, 0.1, 100.0))
    assert _top(scene, _gl(wrong, gl_ctx)) == "aspect-inverted"


@pytest.mark.gl
def test_unencoded_clear_is_named(fig2):
    scene, image = fig2
    planted = image.copy()
    planted[~sr.render(scene).covered] = 51  # 0.2 stored without the sRGB encode
    assert _top(scene, planted) == "clear-not-encoded"


# ---- the command line, the JSON and the report --------------------------------------------


def test_another_size_is_said_before_rendering(tmp_path, monkeypatch, capsys):
    path = tmp_path / "small.png"
    Image.fromarray(np.zeros((90, 160, 3), np.uint8)).save(path)

    def no_render(*a, **k):
        raise AssertionError("rendered before the size check")

    monkeypatch.setattr(sys.modules["softraster.render"], "render", no_render)
    monkeypatch.setattr(sys.modules["softraster.tolerance"], "compute_tolerance", no_render)
    monkeypatch.setattr(sys.modules["softraster.render"], "bounds", no_render)
    assert main(["crosscheck", "fig2-top", "--width", "320", "--height", "180", "--against", str(path), "--no-report"]) == 2
    err = capsys.readouterr().err
    assert "the image is 160x90 but the scene renders at 320x180" in err
    assert "--width 160 --height 90" in err


def test_cli_json_and_report_name_the_mistake(tmp_path, capsys):
    scene = figure_scene("fig2-top", **SMALL)
    path = tmp_path / "flipped.png"
    Image.fromarray(np.ascontiguousarray(sr.render(scene).color[::-1])).save(path)
    report = tmp_path / "report"
    assert main(["crosscheck", "fig2-top", "--width", "320", "--height", "180", "--against", str(path),
                 "--report", str(report)]) == 1
    out = capsys.readouterr().out
    assert "\n  likely cause: the image is upside down (glReadPixels returns the bottom row first): flip it; " \
           "explains 100.0 % of unexplained pixels\n" in out
    saved = json.loads((report / "report.json").read_text())
    assert saved["diagnosis"]["likely"][0]["mistake"] == "rows-flipped"
    assert saved["diagnosis"]["likely"][0]["share"] == 1.0
    page = (report / "index.html").read_text()
    assert "<h2>Diagnosis</h2>" in page and "the image is upside down" in page


# ---- the hooks program mistakes render through ----------------------------------------------


def test_scene_hooks_default_to_the_seed_and_validate():
    light = sr.DirectionalLight((-1.0, 1.0, 0.5))
    assert np.array_equal(light.given_direction, np.float32([-1.0, 1.0, 0.5]))
    assert np.array_equal(light.direction, vmlib.normalize(np.float32([-1.0, 1.0, 0.5])))
    raw = sr.DirectionalLight((-1.0, 1.0, 0.5), normalize=False)
    assert np.array_equal(raw.direction, np.float32([-1.0, 1.0, 0.5]))
    draw = sr.Draw(to_indexed(figure_cylinder()), vmlib.make_scaling(1.0, 2.0, 4.0))
    assert draw.renormalize and draw.normal_matrix_override is None
    assert np.array_equal(draw.normal_matrix(), vmlib.normal_matrix(draw.model2world))
    wrong = sr.Draw(draw.mesh, draw.model2world, normal_matrix_override=np.eye(3))
    assert np.array_equal(wrong.normal_matrix(), np.eye(3, dtype=np.float32))
    with pytest.raises(sr.SceneError, match="normal_matrix_override"):
        sr.Draw(draw.mesh, normal_matrix_override=np.eye(4))
    with pytest.raises(sr.SceneError, match="renormalize"):
        sr.Draw(draw.mesh, renormalize="no")
    for bad in (0, -2.2, float("nan"), "2.2", True):
        with pytest.raises(sr.SceneError, match="output_gamma"):
            sr.Draw(draw.mesh, output_gamma=bad)


@pytest.mark.gl
@pytest.mark.parametrize("variant", [dict(renormalize=False), dict(output_gamma=2.2),
                                     dict(renormalize=False, output_gamma=1.8)])
def test_shader_variants_render_alike_in_every_backend(gl_ctx, variant):
    coarse = make_cylinder(True, 6, (0.4, 0.4, 0.4), vmlib.make_rotation_z(np.pi / 2) @ vmlib.make_scaling(8, 2, 2))
    for shading in ("lit", "normals"):
        scene = sr.Scene([sr.Draw(coarse, shading=shading, **variant)], camera=TOP, **SMALL)
        reference = sr.render(scene)
        assert not np.array_equal(reference.color, sr.render(scene.replace(draws=[sr.Draw(coarse, shading=shading)])).color)
        assert np.array_equal(sr.render(scene, "numba").color, reference.color)
        assert crosscheck(scene, _gl(scene, gl_ctx), reference=reference).ok


def test_assert_matches_reference_names_the_likely_mistake(tmp_path):
    from softraster.testing import assert_matches_reference

    scene = figure_scene("fig2-bottom", **SMALL)
    linear = sr.render(scene.replace(srgb=False)).color
    with pytest.raises(AssertionError, match=r"\nlikely cause: the sRGB encode is missing.*\nreport: .*index.html$"):
        assert_matches_reference(linear, scene, report_dir=tmp_path / "r")


def test_numba_renders_the_program_mistakes_alike():
    scene = _squashed()
    wrong = scene.replace(draws=[sr.Draw(d.mesh, d.model2world, normal_matrix_override=vmlib.mat44_to_mat33(d.model2world))
                                 for d in scene.draws])
    result = crosscheck(scene, sr.render(wrong).color)
    by_numpy, by_numba = diagnose(scene, result, backend="numpy"), diagnose(scene, result, backend="numba")
    assert by_numpy.lines() == by_numba.lines()
    assert by_numpy.likely[0].mistake.name == "normal-matrix-no-inverse"
    assert [(f.mistake.name, f.leftover) for f in by_numpy.tested] == [(f.mistake.name, f.leftover) for f in by_numba.tested]
