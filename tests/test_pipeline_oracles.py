"""The reference pipeline against answers worked out by hand (``docs/PIPELINE.md``).

Every scene here uses the identity camera and projection (``softraster.testing.flat_scene``),
so object coordinates are NDC, ``x_win = (x + 1) W/2``, ``y_win = (y + 1) H/2`` (GL, y up), and
images are read with row 0 at the top. Expected masks are written literally in image
orientation: ``#`` covered, ``.`` not.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

import softraster as sr
from softraster import vmlib
from softraster.testing import PASS_THROUGH_LIGHT, flat_scene, pixels_to_ndc, triangle_soup
from softraster.testing import strategies as sst

F32 = np.float32
DEPTH_MAX = (1 << 24) - 1
RED, GREEN, BLUE = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)

QUAD_NDC = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], F32)  # counter-clockwise in GL


def mask(rows: list[str]) -> np.ndarray:
    return np.array([[ch == "#" for ch in row] for row in rows])


def show(m: np.ndarray) -> str:
    return "\n".join("".join("#" if v else "." for v in row) for row in m)


def render(draws, width, height, **state) -> sr.Frame:
    return sr.render(flat_scene(draws, width, height, **state), "numpy")


def quad_mesh(diagonal: str = "02", z=(0.0, 0.0, 0.0, 0.0), colors=None) -> sr.SimpleMeshData:
    """The full-viewport quad as two GL-counter-clockwise triangles split along ``diagonal``."""
    tris = [(0, 1, 2), (0, 2, 3)] if diagonal == "02" else [(0, 1, 3), (1, 2, 3)]
    pos = np.concatenate([QUAD_NDC, np.asarray(z, F32)[:, None]], axis=1)
    idx = np.array(tris).ravel()
    col = None if colors is None else np.asarray(colors, F32)[idx]
    return triangle_soup(pos[idx], col)


# --- a full-viewport quad covers every pixel exactly once --------------------------------


@pytest.mark.parametrize("size", [(1, 1), (2, 3), (7, 5), (8, 8), (16, 9), (33, 17), (64, 1), (1, 40)])
@pytest.mark.parametrize("diagonal", ["02", "13"])
def test_full_viewport_quad_covers_every_pixel_exactly_once(size, diagonal):
    w, h = size
    mesh = quad_mesh(diagonal)
    together = render(mesh, w, h)
    alone = [render(triangle_soup(mesh.positions[3 * k:3 * k + 3]), w, h, depth_test=False).covered for k in range(2)]
    assert not np.any(alone[0] & alone[1]), "a pixel centre on the diagonal went to both triangles"
    assert np.all(alone[0] | alone[1]), "a pixel centre went to neither triangle"
    np.testing.assert_array_equal(together.primitive, np.where(alone[0], 0, 1))


# --- hand-placed triangles: llvmpipe's tie rule, seen in the picture -------------------

# A centre exactly on an edge belongs to the triangle for which that edge is a *left* edge
# (not horizontal, interior on its +x side) or a *bottom* edge (horizontal, interior above
# it in the picture). That is Direct3D's top-left rule with GL's window y counted as growing
# downwards, as llvmpipe rasterizes into framebuffer objects (tests/test_gl_backend.py shows
# it against llvmpipe).
# Vertices on pixel centres of an 8 x 8 image (x right, y down, in pixels). The four right
# triangles tile the square with corners at the centres (1.5, 1.5) and (5.5, 5.5); that
# square, like any axis-aligned rectangle under this rule, owns the centres with
# 1.5 <= x < 5.5 and 1.5 < y <= 5.5: its left and bottom edges are in, right and top out.
HAND_CASES = {
    # right angle at the top left: top edge y = 1.5 (out), left edge x = 1.5 (in), the
    # hypotenuse x + y = 7 has the triangle on its left: a right edge (centres on it out)
    "top-left corner": ([(1.5, 1.5), (5.5, 1.5), (1.5, 5.5)], [
        "........",
        "........",
        ".###....",
        ".##.....",
        ".#......",
        "........",
        "........",
        "........",
    ]),
    # right angle at the bottom right: bottom edge y = 5.5 (in), right edge x = 5.5 (out),
    # the hypotenuse x + y = 7 has the triangle on its right: a left edge (in)
    "bottom-right corner": ([(5.5, 5.5), (1.5, 5.5), (5.5, 1.5)], [
        "........",
        "........",
        "....#...",
        "...##...",
        "..###...",
        ".####...",
        "........",
        "........",
    ]),
    # right angle at the top right: top edge (out), right edge (out), the diagonal y = x has
    # the triangle on its right: a left edge (in)
    "top-right corner": ([(1.5, 1.5), (5.5, 1.5), (5.5, 5.5)], [
        "........",
        "........",
        "..###...",
        "...##...",
        "....#...",
        "........",
        "........",
        "........",
    ]),
    # right angle at the bottom left: left edge (in), bottom edge (in), the diagonal y = x
    # has the triangle on its left: a right edge (out)
    "bottom-left corner": ([(1.5, 1.5), (1.5, 5.5), (5.5, 5.5)], [
        "........",
        "........",
        ".#......",
        ".##.....",
        ".###....",
        ".####...",
        "........",
        "........",
    ]),
    # corners on pixel corners: no centre on the legs; the hypotenuse x + y = 4 passes
    # through the centres with i + j = 3 and is a right edge (out)
    "pixel corners": ([(0, 0), (4, 0), (0, 4)], [
        "###.....",
        "##......",
        "#.......",
        "........",
        "........",
        "........",
        "........",
        "........",
    ]),
    # a horizontal bottom edge through centres (in) and a vertex exactly on a centre: the
    # apex (3.5, 1.5) lies on two edges, a left one and a right one: out. The legs have
    # slopes of 3/4 px per row: at row j (y = j + 1/2) they run from x = 3.5 - 0.75 (j - 1)
    # (the left leg: in) to x = 3.5 + 0.75 (j - 1) (the right leg: out)
    "apex on a centre": ([(3.5, 1.5), (6.5, 5.5), (0.5, 5.5)], [
        "........",
        "........",
        "...#....",
        "..###...",
        ".#####..",
        "######..",
        "........",
        "........",
    ]),
}


@pytest.mark.parametrize("name", list(HAND_CASES))
@pytest.mark.parametrize("order", [(0, 1, 2), (0, 2, 1), (1, 2, 0), (2, 1, 0)])
def test_hand_placed_triangle_covers_the_pixels_worked_out_by_hand(name, order):
    corners, rows = HAND_CASES[name]
    pos = pixels_to_ndc(*np.array(corners, np.float64)[list(order)].T, 8, 8)
    frame = render(triangle_soup(pos), 8, 8, cull_back_faces=False)
    want = mask(rows)
    assert np.array_equal(frame.covered, want), f"got\n{show(frame.covered)}\nwant\n{show(want)}"


def test_hand_triangles_tile_their_square():
    """The mask strings themselves: the four right triangles own the 4 x 4 square once each."""
    m = [mask(HAND_CASES[k][1]).astype(int) for k in ("top-left corner", "bottom-right corner")]
    n = [mask(HAND_CASES[k][1]).astype(int) for k in ("top-right corner", "bottom-left corner")]
    square = np.zeros((8, 8), int)
    square[2:6, 1:5] = 1
    np.testing.assert_array_equal(m[0] + m[1], square)
    np.testing.assert_array_equal(n[0] + n[1], square)


# --- depth of a tilted plane -------------------------------------------------------------


def test_tilted_plane_depth_is_the_analytic_value_quantised_to_24_bits():
    # z_ndc = 3/8 x + 1/4 y + 1/8: corners -0.5, 0.25, 0.75, 0.0 (dyadic, so exact in float32)
    a, b, c = Fraction(3, 8), Fraction(1, 4), Fraction(1, 8)
    z_corner = [float(a * int(x) + b * int(y) + c) for x, y in QUAD_NDC]
    w, h = 13, 7
    frame = render(quad_mesh(z=z_corner), w, h)
    want = np.empty((h, w), F32)
    for j in range(h):
        for i in range(w):
            x_ndc = Fraction(2 * i + 1, w) - 1
            y_ndc = 1 - Fraction(2 * j + 1, h)  # row 0 is the top: y_win = h - (j + 1/2)
            z_win = (a * x_ndc + b * y_ndc + c) / 2 + Fraction(1, 2)
            scaled = z_win * DEPTH_MAX
            k = round(scaled)
            # far from a rounding tie, so the pipeline's float64 interpolation cannot flip it
            assert abs(abs(scaled - k) - Fraction(1, 2)) > Fraction(1, 10**6)
            want[j, i] = F32(k / DEPTH_MAX)
    np.testing.assert_array_equal(frame.depth, want)
    assert frame.depth.dtype == np.float32


# --- perspective-correct interpolation ---------------------------------------------------


def test_perspective_correct_colour_on_a_receding_quad():
    """A quad whose top edge is three times as far as its bottom edge, red from 0 to 1 upwards.

    The projection maps object ``(x, y, z)`` to clip ``(x, y, 0, z)``: ``w = z``. Bottom
    corners ``(+-1, -1, 1)`` and top corners ``(+-3, 3, 3)`` project to the viewport's corners;
    the quad is planar (``z = (y + 3) / 2``) and red is ``(y + 1) / 4`` on it, an affine function
    of the object position, so at screen height ``s`` (0 at the bottom, 1 at the top) the exact
    perspective-correct value is ``(s/3) / ((1 - s) + s/3)``: 1/4 at the centre, where
    screen-linear interpolation would give 1/2.
    """
    w = h = 9
    pos = np.array([[-1, -1, 1], [1, -1, 1], [3, 3, 3], [-3, 3, 3]], F32)
    red = (pos[:, 1] + 1) / 4
    col = np.stack([red, np.zeros(4), 1 - red], axis=1)
    idx = [0, 1, 2, 0, 2, 3]
    proj = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 1, 0]], F32)
    scene = sr.Scene([sr.Draw(triangle_soup(pos[idx], col[idx]))], width=w, height=h, camera=np.eye(4),
                     projection=proj, light=PASS_THROUGH_LIGHT)
    frame = sr.render(scene, "numpy")
    assert frame.covered.all()
    s = (h - (np.arange(h) + 0.5)) / h  # screen height of row j's centres
    exact = (s / 3) / ((1 - s) + s / 3)
    # float32 arithmetic: barycentrics rounded to float32, 1/w = 1/3 rounded, three products
    # and sums, one divide, then the weighted sum of colours: a few ulp of 1.0 (1.2e-7 each)
    tol = 8 * float(np.finfo(F32).eps)
    np.testing.assert_allclose(frame.linear[:, :, 0], np.repeat(exact[:, None], w, axis=1), rtol=0, atol=tol)
    np.testing.assert_allclose(frame.linear[:, :, 2], np.repeat(1 - exact[:, None], w, axis=1), rtol=0, atol=tol)
    assert abs(frame.linear[4, 4, 0] - 0.25) <= tol
    assert abs(frame.linear[4, 4, 0] - 0.5) > 0.2  # not the screen-linear value
    # and 0.25 is sRGB-encoded exactly: 255 * (1.055 * 0.25**(1/2.4) - 0.055) = 136.96
    assert frame.color[4, 4, 0] == 137


# --- the depth test, draw order, culling -------------------------------------------------

SMALL_TRI = pixels_to_ndc([2, 10, 2], [2, 2, 10], 12, 12)[[0, 2, 1]]  # counter-clockwise in GL


def flat(positions, z, color):
    pos = np.concatenate([positions, np.full((len(positions), 1), z, F32)], axis=1)
    return triangle_soup(pos, color)


@pytest.mark.parametrize("near_first", [True, False])
def test_the_nearer_triangle_wins_whatever_the_draw_order(near_first):
    far = quad_mesh(z=(0.5, 0.5, 0.5, 0.5), colors=[RED] * 4)
    near = flat(SMALL_TRI, -0.5, GREEN)
    draws = [near, far] if near_first else [far, near]
    frame = render(draws, 12, 12)
    inside = render(near, 12, 12).covered
    assert inside.sum() > 20
    near_draw = 0 if near_first else 1
    np.testing.assert_array_equal(frame.draw_index(), np.where(inside, near_draw, 1 - near_draw))
    np.testing.assert_array_equal(frame.color[inside], np.tile([0, 255, 0], (inside.sum(), 1)))
    np.testing.assert_array_equal(frame.color[~inside], np.tile([255, 0, 0], ((~inside).sum(), 1)))
    np.testing.assert_array_equal(frame.depth[inside], F32(round(0.25 * DEPTH_MAX) / DEPTH_MAX))
    np.testing.assert_array_equal(frame.depth[~inside], F32(round(0.75 * DEPTH_MAX) / DEPTH_MAX))


def test_equal_depth_the_earlier_draw_wins():
    first, second = flat(SMALL_TRI, 0.25, RED), flat(SMALL_TRI, 0.25, GREEN)
    frame = render([first, second], 12, 12)
    inside = frame.covered
    assert inside.sum() > 20
    np.testing.assert_array_equal(frame.draw_index()[inside], 0)
    np.testing.assert_array_equal(frame.color[inside], np.tile([255, 0, 0], (inside.sum(), 1)))


def test_equal_depth_the_earlier_triangle_of_a_draw_wins():
    both = flat(np.concatenate([SMALL_TRI, SMALL_TRI]), 0.25, RED)
    colors = both.colors.copy()
    colors[3:] = GREEN
    frame = render(sr.SimpleMeshData(both.positions, colors, both.normals), 12, 12)
    inside = frame.covered
    assert inside.sum() > 20
    np.testing.assert_array_equal(frame.primitive[inside], 0)
    np.testing.assert_array_equal(frame.color[inside], np.tile([255, 0, 0], (inside.sum(), 1)))


def test_depth_test_off_the_later_draw_wins_and_depth_stays_cleared():
    near, far = flat(SMALL_TRI, -0.5, RED), flat(SMALL_TRI, 0.5, GREEN)
    frame = render([near, far], 12, 12, depth_test=False)
    inside = frame.covered
    assert inside.sum() > 20
    np.testing.assert_array_equal(frame.draw_index()[inside], 1)
    np.testing.assert_array_equal(frame.color[inside], np.tile([0, 255, 0], (inside.sum(), 1)))
    np.testing.assert_array_equal(frame.depth, np.ones((12, 12), F32))


def test_culling_drops_a_back_face_and_keeps_a_front_face():
    front = flat(SMALL_TRI, 0.0, RED)  # counter-clockwise in GL window space
    back = flat(SMALL_TRI[[0, 2, 1]], 0.0, RED)  # clockwise in GL, counter-clockwise in the image
    front_on = render(front, 12, 12, cull_back_faces=True).covered
    assert front_on.sum() > 20
    assert not render(back, 12, 12, cull_back_faces=True).covered.any()
    np.testing.assert_array_equal(render(back, 12, 12, cull_back_faces=False).covered, front_on)
    np.testing.assert_array_equal(render(front, 12, 12, cull_back_faces=False).covered, front_on)


def test_back_face_orientation_is_read_in_gl_window_space():
    """GL window space has y up: the image's top-left pixel region is at high GL y.

    The triangle (0,0), (4,0), (0,4) in *image* pixels runs right along the top row, then down
    to the left: clockwise on screen, so back-facing (culled), while its mirror image
    (0,0), (0,4), (4,0) is front-facing.
    """
    cw_on_screen = pixels_to_ndc([0, 4, 0], [0, 0, 4], 8, 8)
    ccw_on_screen = cw_on_screen[[0, 2, 1]]
    assert not render(triangle_soup(cw_on_screen), 8, 8).covered.any()
    assert render(triangle_soup(ccw_on_screen), 8, 8).covered.sum() == 6


def test_lit_shading_of_a_known_normal_and_light():
    """``(ambient + max(0, n.l) diffuse) * colour``, computed in float64 from the same inputs."""
    light = sr.DirectionalLight(direction=(0.0, 0.0, 1.0), diffuse=(0.5, 0.25, 1.0), ambient=(0.125, 0.125, 0.0))
    normal = (0.0, 0.8, 0.6)
    mesh = triangle_soup(np.concatenate([QUAD_NDC[[0, 1, 2]], np.zeros((3, 1), F32)], axis=1), (0.5, 1.0, 1.0), normal)
    frame = render(sr.Draw(mesh, shading="lit"), 4, 4, light=light)
    n = np.array(normal, F32).astype(np.float64)
    n /= np.linalg.norm(n)
    want = (np.array([0.125, 0.125, 0.0]) + max(0.0, n[2]) * np.array([0.5, 0.25, 1.0])) * np.array([0.5, 1.0, 1.0])
    got = frame.linear[frame.covered]
    assert got.shape[0] == 10  # the lower-right half of 4 x 4, the diagonal (a left edge) included
    # float32 normalize, dot and multiply-adds: within a few ulp of values below 1
    np.testing.assert_allclose(got, np.tile(want, (got.shape[0], 1)), rtol=0, atol=4e-7)
    off = frame.linear[~frame.covered]
    np.testing.assert_array_equal(off, np.tile(F32(0.2), off.shape))


def test_normals_shading_uses_the_inverse_transpose():
    """``shading="normals"`` shows ``normalize(N @ n)`` with ``N`` the inverse transpose.

    Under ``S(2, 1, 1)`` the normal ``(1, 0, 1)`` becomes ``(1/2, 0, 1)``, i.e.
    ``(1, 0, 2)/sqrt 5``; the wrong matrix ``M`` itself would give ``(2, 0, 1)/sqrt 5``.
    """
    pos = np.array([[-0.5, -1, 0], [0.5, -1, 0], [0.5, 1, 0]], F32)
    mesh = triangle_soup(pos, normals=(1.0, 0.0, 1.0))
    frame = render(sr.Draw(mesh, model2world=vmlib.make_scaling(2, 1, 1), shading="normals"), 4, 4)
    got = frame.linear[frame.covered]
    assert got.shape[0] == 10
    want = np.array([1.0, 0.0, 2.0]) / np.sqrt(5.0)
    # float32 inverse (rounded once), normal matrix product and normalize, twice: a few ulp
    np.testing.assert_allclose(got, np.tile(want, (got.shape[0], 1)), rtol=0, atol=1e-6)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(sst.affine_transforms(max_condition=50.0), sst.unit_vectors())
def test_normals_shading_under_any_affine_model_transform(model, normal):
    """Under a random invertible ``model2world`` (rotation, mirror, shear, non-uniform scale,
    translation), the normals shader shows ``normalize(M^-T n)``, clamped to [0, 1].

    The mesh is ``M^-1`` of a fixed on-screen triangle, so the drawn triangle is (up to
    rounding) the same whatever ``M`` is; culling is off because a mirror flips winding.
    """
    world = np.array([[-0.8, -0.8, 0.0, 1], [0.8, -0.8, 0.0, 1], [0.0, 0.8, 0.0, 1]])
    obj = (np.linalg.inv(model.astype(np.float64)) @ world.T).T[:, :3]
    mesh = triangle_soup(obj.astype(F32), normals=normal)
    frame = render(sr.Draw(mesh, model2world=model, shading="normals"), 8, 8, cull_back_faces=False)
    got = frame.linear[frame.covered]
    assert got.shape[0] >= 15
    n = np.linalg.inv(model.astype(np.float64)[:3, :3]).T @ normal.astype(np.float64)
    want = np.clip(n / np.linalg.norm(n), 0, 1)
    # float32: the inverse is rounded once (relative error ~ cond * eps), then a 3 x 3 product
    # and a normalize: within cond * a few eps of the float64 value
    tol = 8 * float(np.finfo(F32).eps) * sst.condition_number(model)
    np.testing.assert_allclose(got, np.tile(want, (got.shape[0], 1)), rtol=0, atol=tol)
