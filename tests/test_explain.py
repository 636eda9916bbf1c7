"""``softraster.explain`` and ``softraster explain``: the history of one pixel.

The hand-built scenes use the identity camera and projection (``flat_scene``): object
coordinates are NDC and ``w = 1``, so corners, depths and barycentrics are exact binary
fractions worked out here by hand.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_crosscheck import wild_scenes

import softraster as sr
from softraster.cli import main
from softraster.explain import explain_pixels
from softraster.figures import figure_scene
from softraster.testing import flat_scene, pixels_to_ndc, triangle_soup
from softraster import tolerance
from softraster.tolerance import compute_tolerance

F32 = np.float32
DEPTH_MAX = (1 << 24) - 1
RED, GREEN = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)
QUAD_NDC = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], F32)  # counter-clockwise in GL


def flat(corners_px, z, color, size=12):
    """A one-triangle soup from image-orientation pixel corners, at NDC depth ``z``."""
    xy = pixels_to_ndc(*np.array(corners_px, np.float64).T, size, size)
    return triangle_soup(np.concatenate([xy, np.full((3, 1), z, F32)], axis=1), color)


def quad(z, color):
    """The full-viewport quad as triangles (0, 1, 2) and (0, 2, 3): its diagonal runs from
    the bottom left to the top right of the picture."""
    pos = np.concatenate([QUAD_NDC, np.full((4, 1), z, F32)], axis=1)[[0, 1, 2, 0, 2, 3]]
    return triangle_soup(pos, color)


# counter-clockwise in GL (y up): corners (2, 2), (2, 10), (10, 2) of the picture, 12 x 12
SMALL = [(2, 2), (2, 10), (10, 2)]


def summary(f):
    return (f.draw, f.triangle, f.depth_test, f.held)


def test_two_overlapping_triangles_the_far_one_first():
    scene = flat_scene([quad(0.5, RED), flat(SMALL, -0.5, GREEN)], 12, 12)
    h = sr.explain(scene, 4, 4)
    owner = int(sr.render(flat_scene(quad(0.5, RED), 12, 12)).triangle_index()[4, 4])
    assert [summary(f) for f in h.fragments] == [(0, owner, "passed", None), (1, 0, "passed", [0, owner])]
    far, near = h.fragments
    assert (far.depth, far.depth24) == (0.75, round(0.75 * DEPTH_MAX))
    assert (near.depth, near.depth24) == (0.25, round(0.25 * DEPTH_MAX))
    assert (far.held_depth24, near.held_depth24) == (DEPTH_MAX, far.depth24)
    # centre (4.5, 4.5) in the triangle with corners (2, 2), (2, 10), (10, 2)
    assert {(c.x, c.y): c.bary for c in near.corners} == {(2.0, 2.0): 0.375, (2.0, 10.0): 0.3125, (10.0, 2.0): 0.3125}
    assert (near.color, near.shader_output, near.code) == (list(GREEN), list(GREEN), [0, 255, 0])
    assert (far.code, near.piece, far.piece) == ([255, 0, 0], False, False)
    assert (h.final_code, h.final_from, h.skipped) == ([0, 255, 0], [1, 0], [])


def test_two_overlapping_triangles_the_near_one_first():
    scene = flat_scene([flat(SMALL, -0.5, GREEN), quad(0.5, RED)], 12, 12)
    h = sr.explain(scene, 4, 4)
    owner = int(sr.render(flat_scene(quad(0.5, RED), 12, 12)).triangle_index()[4, 4])
    assert [summary(f) for f in h.fragments] == [(0, 0, "passed", None), (1, owner, "failed", [0, 0])]
    assert (h.final_code, h.final_from) == ([0, 255, 0], [0, 0])


def test_equal_depth_the_later_draw_fails_and_depth_off_the_later_wins():
    draws = [flat(SMALL, 0.25, RED), flat(SMALL, 0.25, GREEN)]
    h = sr.explain(flat_scene(draws, 12, 12), 4, 4)
    assert [summary(f) for f in h.fragments] == [(0, 0, "passed", None), (1, 0, "failed", [0, 0])]
    assert "depth" in h.bounds.reasons  # two surfaces at one depth: either may show
    assert [f.held_depth24 for f in h.fragments] == [DEPTH_MAX, round(0.625 * DEPTH_MAX)]
    h = sr.explain(flat_scene(draws, 12, 12, depth_test=False), 4, 4)
    assert [summary(f) for f in h.fragments] == [(0, 0, "off", None), (1, 0, "off", [0, 0])]
    assert [f.held_depth24 for f in h.fragments] == [None, None]
    assert h.final_code == [0, 255, 0]


def test_a_back_face_is_culled_and_the_clear_shows():
    back = flat([SMALL[0], SMALL[2], SMALL[1]], 0.0, RED)  # clockwise in GL's window space
    h = sr.explain(flat_scene(back, 12, 12), 4, 4)
    assert h.fragments == []
    assert [(s.draw, s.triangle, s.why) for s in h.skipped] == [(0, 0, "culled")]
    assert h.final_code == h.clear_code == [124, 124, 124] and h.final_from is None
    h = sr.explain(flat_scene(back, 12, 12, cull_back_faces=False), 4, 4)
    assert [summary(f) for f in h.fragments] == [(0, 0, "passed", None)] and h.skipped == []


def test_a_centre_on_the_shared_diagonal_goes_to_the_triangle_on_its_right():
    # 8 x 8: the diagonal x_img + y_img = 8 passes through the centres with i + j = 7
    scene = flat_scene(quad(0.0, RED), 8, 8)
    h = sr.explain(scene, 3, 4)
    # triangle 0 = (-1, -1), (1, -1), (1, 1): the lower right half, to the diagonal's right
    assert [summary(f) for f in h.fragments] == [(0, 0, "passed", None)]
    # centre (3.5, 4.5): 3.5/8 of the way from the diagonal's end (0, 8) to its end (8, 0)
    assert {(c.x, c.y): c.bary for c in h.fragments[0].corners} == {(0.0, 8.0): 0.5625, (8.0, 0.0): 0.4375, (8.0, 8.0): 0.0}
    assert [(s.triangle, s.why, s.steps) for s in h.skipped] == [(1, "near miss", 0.0)]
    # either triangle may own it on another GPU; both are red, and nothing else can show
    assert (h.bounds.reasons, h.bounds.lower, h.bounds.upper) == (["edge"], [254, 0, 0], [255, 1, 1])
    assert "draw 0 triangle 0 (the centre on its edge), draw 0 triangle 1 (the centre on its edge)" in h.bounds.notes[0]
    h = sr.explain(scene, 4, 4)  # just right of the diagonal: inside triangle 0, no tie
    assert [summary(f) for f in h.fragments] == [(0, 0, "passed", None)]


def test_clipped_at_the_near_plane():
    # A = (-1, -1, -3) lies in front of the near plane z = -1, B = (1, -1, 1) and C = (-1, 1, 1)
    # behind it: z_ndc = -3 + 2 (x + 1) + 2 (y + 1), the cut runs along (x + 1) + (y + 1) = 1
    tri = triangle_soup(np.array([[-1, -1, -3], [1, -1, 1], [-1, 1, 1]], F32), RED)
    scene = flat_scene(tri, 8, 8)
    near = sr.explain(scene, 0, 7)  # NDC (-0.875, -0.875): z_ndc = -2.5, clipped away
    assert near.fragments == []
    assert [(s.draw, s.triangle, s.why) for s in near.skipped] == [(0, 0, "clipped away")]
    assert "in front of the near plane (z_ndc -2.5000)" in near.skipped[0].detail
    inside = sr.explain(scene, 3, 4)  # NDC (-0.125, -0.125): z_ndc = 0.5, window depth 0.75
    assert [(f.draw, f.triangle, f.piece, f.depth_test) for f in inside.fragments] == [(0, 0, True, "passed")]
    assert inside.fragments[0].depth24 == round(0.75 * DEPTH_MAX)
    assert inside.skipped == []


def test_clipped_at_the_near_plane_in_perspective_every_pixel_is_drawn_or_clipped_away():
    # the eye at the origin looking down -z (near plane 0.1): a wall receding from 0.05 on the
    # left to 0.15 on the right, wider and taller than the view, crosses the near plane
    a, b = -0.05, -0.15
    pos = np.array([[-0.2, -1, a], [0.2, -1, b], [0.2, 1, b], [-0.2, -1, a], [0.2, 1, b], [-0.2, 1, a]], F32)
    scene = sr.Scene([sr.Draw(triangle_soup(pos, RED))], width=32, height=18, camera=np.eye(4, dtype=F32),
                     cull_back_faces=False)
    covered = sr.render(scene).covered
    assert 0 < covered.sum() < covered.size
    for h in explain_pixels(scene, [(x, y) for y in (0, 9, 17) for x in range(32)]):
        away = [s for s in h.skipped if s.why == "clipped away"]
        if covered[h.y, h.x]:
            assert away == [] and all(f.piece for f in h.fragments), (h.x, h.y)
        else:
            assert h.fragments == [] and [s.triangle for s in away] in ([0], [1], [0, 1]), (h.x, h.y)
            assert all("in front of the near plane" in s.detail for s in away)


def _assert_ends_as_the_frame(h, frame, full):
    """History ``h`` ends in the frame's value and owner at its pixel, with the bounds ``full`` has there."""
    x, y = h.x, h.y
    assert h.final_code == frame.color[y, x].tolist(), (x, y)
    owner = None if frame.primitive[y, x] < 0 else [int(frame.draw_index()[y, x]), int(frame.triangle_index()[y, x])]
    assert h.final_from == owner, (x, y)
    assert (h.bounds.lower, h.bounds.upper) == (full.lower[y, x].tolist(), full.upper[y, x].tolist()), (x, y)
    assert h.bounds.reasons == [n for b, n in ((1, "edge"), (2, "depth"), (4, "interpolation")) if full.reason[y, x] & b]


def _check_every_pixel(scene, against=None):
    frame = sr.render(scene)
    full = compute_tolerance(scene)
    for y in range(scene.height):
        for x in range(scene.width):
            h = sr.explain(scene, x, y)
            _assert_ends_as_the_frame(h, frame, full)


def test_final_value_and_bounds_equal_the_frame_at_every_pixel_of_a_small_scene():
    draws = [quad(0.5, RED), flat(SMALL, -0.5, GREEN), flat([(1, 9), (11, 11), (11, 3.3)], 0.0, (0.2, 0.4, 0.9)),
             flat([(0.5, 0.5), (3, 11.7), (6.02, 0.5)], -0.49999, (0.9, 0.9, 0.1))]
    _check_every_pixel(flat_scene(draws, 12, 12))


def test_final_value_and_bounds_equal_the_frame_at_every_pixel_of_a_perspective_scene():
    # a small perspective view of the lit cylinder: clipped neither, but shared edges, culling
    cyl = sr.make_cylinder(True, 16, (0.4, 0.4, 0.4))
    scene = sr.Scene([sr.Draw(cyl)], width=24, height=16, camera=sr.OrbitCamera(phi=0.3, theta=0.4, radius=3))
    _check_every_pixel(scene)


def test_the_bounds_of_armadillo_pixels_equal_the_full_frame_bounds():
    scene = figure_scene("fig3-normals-three-quarter", width=320, height=180)
    full = compute_tolerance(scene)
    frame = sr.render(scene)
    loose = np.argwhere(full.reason != 0)
    rng = np.random.default_rng(9)
    picks = [tuple(p) for p in loose[rng.choice(len(loose), 12, replace=False)]] + [(90, 160), (0, 0)]
    for y, x in picks:
        h = sr.explain(scene, int(x), int(y))
        assert (h.bounds.lower, h.bounds.upper) == (full.lower[y, x].tolist(), full.upper[y, x].tolist()), (x, y)
        assert h.final_code == frame.color[y, x].tolist()
        assert bool(h.bounds.notes) == bool(h.bounds.reasons)


def test_against_an_image_says_whether_the_value_is_admissible():
    scene = flat_scene([quad(0.5, RED), flat(SMALL, -0.5, GREEN)], 12, 12)
    image = sr.render(scene).color.copy()
    h = sr.explain(scene, 4, 4, against=image, against_name="mine.png")
    assert (h.against.value, h.against.admissible, h.against.classification) == ([0, 255, 0], True, "equal")
    image[4, 4] = (0, 254, 1)
    assert sr.explain(scene, 4, 4, against=image).against.classification == "rounding"
    image[4, 4] = (255, 0, 0)  # the hidden surface: a depth-test error
    a = sr.explain(scene, 4, 4, against=image).against
    assert (a.admissible, a.classification) == (False, "unexplained")
    assert "outside the bounds (0, 254, 0) .. (1, 255, 1)" in a.why
    with pytest.raises(ValueError, match="is 11x12, the scene 12x12"):
        sr.explain(scene, 4, 4, against=image[:, 1:])


@pytest.mark.parametrize("x, y", [(12, 0), (0, 12), (-1, 3)])
def test_a_pixel_outside_the_image_is_a_clear_error(x, y):
    scene = flat_scene(quad(0.5, RED), 12, 12)
    with pytest.raises(ValueError, match=r"= -?\d+ is outside the image \(0 <= [xy] < 12\)"):
        sr.explain(scene, x, y)
    with pytest.raises(TypeError, match=r"x = 2.5: a pixel index is a whole number"):
        sr.explain(scene, 2.5, y)


def test_to_dict_is_json_and_the_text_names_every_event():
    scene = flat_scene([quad(0.5, RED), flat(SMALL, -0.5, GREEN)], 12, 12)
    h = sr.explain(scene, 4, 4)
    d = json.loads(json.dumps(h.to_dict()))
    assert d["final_code"] == [0, 255, 0] and d["fragments"][1]["held"] == [0, h.fragments[0].triangle]
    text = h.format_text()
    assert f"draw 1 triangle 0: depth test passed against draw 0 triangle {h.fragments[0].triangle} (buffer 12582911)" in text
    assert "final: (0, 255, 0) from draw 1 triangle 0" in text


# ---- the command line -------------------------------------------------------------------


def test_cli_explain_matches_the_frame_and_judges_an_image(capsys, tmp_path):
    from softraster.images import save_png

    scene = figure_scene("fig2-top", width=160, height=90)
    image = sr.render(scene).color.copy()
    image[45, 80] = 255 - image[45, 80]
    save_png(tmp_path / "mine.png", image)
    args = ["explain", "fig2-top", "80", "45", "--width", "160", "--height", "90"]
    assert main(args + ["--json", "--against", str(tmp_path / "mine.png")]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["final_code"] == (255 - image[45, 80]).tolist()
    assert (d["against"]["value"], d["against"]["admissible"]) == (image[45, 80].tolist(), False)
    assert main(args) == 0
    out = capsys.readouterr().out
    assert out.startswith("pixel (80, 45) of 160x90 (row 0 at the top)") and "final: " in out


@pytest.mark.parametrize("argv, message", [
    (["fig2-top", "160", "3", "--width", "160", "--height", "90"], "pixel (160, 3) is outside the 160x90 image"),
    (["fig2-top", "3", "90", "--width", "160", "--height", "90"], "pixel (3, 90) is outside the 160x90 image"),
    (["fig2", "3", "4"], "fig2 is a sheet of 3 views; name one"),
    (["fig2-tpo", "3", "4"], "did you mean 'fig2-top'"),
    (["fig2-top", "3", "4", "--against", "nothing-here.png"], "nothing-here.png: no such file"),
])
def test_cli_explain_bad_input_exits_2(argv, message, capsys):
    assert main(["explain"] + argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_cli_explain_negative_pixel_is_an_argument_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["explain", "fig2-top", "-3", "4"])
    assert exc.value.code == 2


def test_explain_pixels_gives_the_histories_explain_gives_one_by_one():
    scene = figure_scene("fig2-default", width=96, height=54)
    full = compute_tolerance(scene)
    pixels = [(48, 27), (10, 40), (47, 20), (95, 53), (0, 0)]
    together = explain_pixels(scene, pixels)
    given = explain_pixels(scene, pixels, tolerance=full)
    for (x, y), a, b in zip(pixels, together, given):
        assert a.to_dict() == b.to_dict() == sr.explain(scene, x, y).to_dict()


def test_a_window_of_the_tolerance_equals_the_whole_frame_there(monkeypatch):
    scene = figure_scene("fig3-lit-three-quarter", width=160, height=90)
    full = compute_tolerance(scene)
    near, draws_near_window = [], tolerance.draws_near_window  # (found once, for both passes)
    monkeypatch.setattr(tolerance, "draws_near_window", lambda *a: near.append(a) or draws_near_window(*a))
    part = compute_tolerance(scene, window=(61, 98, 20, 57))
    assert len(near) == 1
    for got, want in ((part.lower, full.lower), (part.upper, full.upper), (part.reason, full.reason)):
        np.testing.assert_array_equal(got, want[20:58, 61:99])
    with pytest.raises(ValueError, match=r"window \(5, 4, 0, 0\) .* is not a box inside the 160x90 frame"):
        compute_tolerance(scene, window=(5, 4, 0, 0))


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene=wild_scenes(), seed=st.integers(0, 2**32 - 1))
def test_random_scenes_final_values_owners_and_bounds_equal_the_frame(scene, seed):
    """Triangles inside, across and beyond the viewport and the near plane, every GL state:
    at covered and uncovered pixels, the history ends in the frame's value and owner, and
    its bounds (computed for the pixels' box only) are the whole frame's."""
    frame = sr.render(scene)
    full = compute_tolerance(scene)
    rng = np.random.default_rng(seed)
    covered = np.argwhere(frame.covered)
    picks = [covered[i] for i in rng.choice(len(covered), min(len(covered), 24), replace=False)] if len(covered) else []
    picks += [rng.integers(0, (scene.height, scene.width)) for _ in range(6)]
    pixels = [(int(x), int(y)) for y, x in picks]
    for h in explain_pixels(scene, pixels):
        _assert_ends_as_the_frame(h, frame, full)


@pytest.mark.gl
def test_cli_explain_against_gl_judges_llvmpipes_pixel(gl_ctx, capsys):
    # gl_ctx: OpenGL is here (the CLI makes its own context)
    argv = ["explain", "fig2-top", "80", "45", "--width", "160", "--height", "90", "--against", "gl", "--json"]
    assert main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    gl = sr.render(figure_scene("fig2-top", width=160, height=90), "gl", ctx=gl_ctx)
    assert d["against"]["name"] == gl.renderer and d["against"]["value"] == gl.color[45, 80].tolist()
    assert d["against"]["admissible"] is True
