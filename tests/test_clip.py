"""Clipping (``docs/PIPELINE.md`` step 3): near/far clipping in clip space, the x/y guard band.

The module-level tests call ``softraster.pipeline.clip`` directly; the render-level ones
check what reaches the image against an independent float64 model: the triangle clipped
against the near and far planes (a Sutherland-Hodgman written here again), projected to the
window. Its projection is a convex polygon, so a pixel centre more than a margin inside
(outside) every (some) edge is surely covered (not covered), whatever the snapping and
float32 rounding do; only centres within the margin of an edge are left undecided.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import softraster as sr
from softraster import vmlib
from softraster.pipeline import clip, vertex
from softraster.testing import PASS_THROUGH_LIGHT, flat_scene, pixel_centres_fixed, triangle_soup

F32 = np.float32
DEPTH_MAX = (1 << 24) - 1
PROPS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
W, H = 24, 16
NEAR, FAR = 0.5, 5.0
PROJ = vmlib.make_perspective_projection(np.pi / 2, W / H, NEAR, FAR)
NEAR_PLANE, FAR_PLANE = np.array([0, 0, 1, 1.0]), np.array([0, 0, -1, 1.0])

coord = st.floats(-1.0, 1.0, allow_nan=False, width=32)


# --- the clip module ---------------------------------------------------------------------


@st.composite
def inside_triangles(draw):
    """``(3, 4) float32`` clip positions with ``|x|, |y|, |z| <= w``, ``w`` in [1/8, 10]."""
    rows = []
    for _ in range(3):
        w = F32(draw(st.floats(0.125, 10.0, width=32)))
        rows.append([F32(draw(coord)) * w for _ in range(3)] + [w])  # |u| <= 1: |u w| <= w after rounding
    return np.array(rows, F32)


@PROPS
@given(inside_triangles(), st.sampled_from([(W, H), (1280, 720), (7, 3)]))
def test_a_triangle_inside_the_frustum_is_not_clipped(pos, size):
    planes = clip.clip_planes(*size)
    tri = np.array([[0, 1, 2]])
    inside, crossing = clip.classify(pos, tri, planes)
    assert inside.tolist() == [True] and crossing.tolist() == [False]
    var = np.arange(9, dtype=F32).reshape(3, 3)
    new_pos, new_var, new_tri, source = clip.clip_triangles(pos[tri], var[tri], planes)
    assert new_tri.shape == (1, 3) and source.tolist() == [0]
    got = new_pos[new_tri[0]]
    # the same corners, in the same cyclic order (a rotation of (0, 1, 2) at most)
    rotations = [np.roll(pos, -k, axis=0) for k in range(3)]
    k = next((k for k, r in enumerate(rotations) if np.array_equal(got, r)), None)
    assert k is not None, f"clip changed an inside triangle:\n{pos}\n->\n{got}"
    np.testing.assert_array_equal(new_var[new_tri[0]], np.roll(var, -k, axis=0))


def test_classify_drops_triangles_outside_one_plane_and_non_finite_ones():
    planes = clip.clip_planes(W, H)
    pos = np.array([
        [0, 0, 0, 1], [0.5, 0, 0, 1], [0, 0.5, 0, 1],  # inside
        [0, 0, 2, 1], [0.5, 0, 3, 1], [0, 0.5, 1.5, 1],  # beyond far
        [0, 0, -2, 1], [0.5, 0, -3, 1], [0, 0.5, -1.5, 1],  # before near
        [0, 0, -2, 1], [0.5, 0, 0, 1], [0, 0.5, 0, 1],  # crossing near
        [np.nan, 0, 0, 1], [0.5, 0, 0, 1], [0, 0.5, 0, 1],  # NaN
        [np.inf, 0, 0, 1], [0.5, 0, 0, 1], [0, 0.5, 0, 1],  # infinite
    ], F32)
    tri = np.arange(18).reshape(6, 3)
    inside, crossing = clip.classify(pos, tri, planes)
    assert inside.tolist() == [True, False, False, False, False, False]
    assert crossing.tolist() == [False, False, False, True, False, False]


def test_near_plane_cut_by_hand():
    """A = (0, 0, -3, 1) is in front of the near plane (z + w = -2), B, C behind it (z + w = 2).

    The cuts lie halfway along AB and CA: (0.5, 0, -1, 1) and (0, 0.5, -1, 1), exactly; the
    polygon keeps the original winding: cut(AB), B, C, cut(CA), fanned from its first vertex.
    """
    pos = np.array([[0, 0, -3, 1], [1, 0, 1, 1], [0, 1, 1, 1]], F32)
    var = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]], F32)
    poly_pos, poly_var, count = clip.clip_polygons(pos[None], var[None], clip.clip_planes(W, H))
    assert count.tolist() == [4]
    want_pos = np.array([[0.5, 0, -1, 1], [1, 0, 1, 1], [0, 1, 1, 1], [0, 0.5, -1, 1]], F32)
    want_var = np.array([[0.5, 0.5, 0], [0, 1, 0], [0, 0, 1], [0.5, 0, 0.5]], F32)
    got = [(np.roll(poly_pos[0, :4], -k, axis=0), np.roll(poly_var[0, :4], -k, axis=0)) for k in range(4)]
    assert any(np.array_equal(p, want_pos) and np.array_equal(v, want_var) for p, v in got), poly_pos[0, :4]
    new_pos, new_var, new_tri, source = clip.clip_triangles(pos[None], var[None], clip.clip_planes(W, H))
    assert source.tolist() == [0, 0] and new_tri.shape == (2, 3)
    # the two pieces cover the polygon: same vertex set, a fan (0, j, j+1)
    assert {tuple(r) for r in new_pos[new_tri].reshape(-1, 4).tolist()} == {tuple(r) for r in want_pos.tolist()}


@st.composite
def clip_space_triangles(draw, n=3):
    """``(n, 4) float32`` clip positions with ``w`` in [-2, 4] and ``x, y, z`` in [-6, 6]."""
    return np.array([[draw(st.floats(-6, 6, width=32)) for _ in range(3)] + [draw(st.floats(-2, 4, width=32))]
                     for _ in range(n)], F32)


@PROPS
@given(clip_space_triangles())
def test_clipped_pieces_are_inside_and_interpolate_consistently(pos):
    """Each new vertex is a convex combination of the corners, with the same weights for its
    position and its varyings (varyings = the identity: a vertex's varyings *are* its weights),
    and it lies on the inner side of every plane up to float32 rounding."""
    planes = clip.clip_planes(W, H)
    tri = np.array([[0, 1, 2]])
    inside, crossing = clip.classify(pos, tri, planes)
    assume(crossing[0])
    var = np.eye(3, dtype=F32)
    new_pos, new_var, new_tri, source = clip.clip_triangles(pos[tri], var[tri], planes)
    assert np.all(source == 0)
    used = np.unique(new_tri)
    lam = new_var[used].astype(np.float64)
    scale = np.abs(pos).max()
    assert np.all(lam >= -1e-6) and np.allclose(lam.sum(axis=1), 1.0, atol=1e-5)
    # float32 interpolation a + t (b - a), up to 6 planes in sequence: each cut is off by a
    # few ulp of the largest coordinate (cancellation in a + t (b - a) when t is near 1)
    eps = float(np.finfo(F32).eps)
    np.testing.assert_allclose(new_pos[used], lam @ pos.astype(np.float64), rtol=0, atol=32 * eps * scale)
    # ... and a plane's distance errs by that times the plane's coefficients (the guard band
    # planes have a w coefficient of 1 + 2 * 16384 / size, about 2000 here)
    d = clip.plane_distances(new_pos[used].astype(np.float64), planes.astype(np.float64))
    assert np.all(d >= -32 * eps * scale * np.abs(planes).sum(axis=1))


@st.composite
def projected_points(draw, n):
    """``(n, 4) float32`` clip positions of eye-space points in ``[-3, 3]^2 x [-9, 1.5]``
    under :data:`PROJ` (as the vertex stage computes them): some behind the eye, some in
    front of the near or beyond the far plane."""
    c = [st.floats(-3, 3, width=32), st.floats(-3, 3, width=32), st.floats(-9, 1.5, width=32)]
    pts = np.array([[draw(x) for x in c] for _ in range(n)], F32)
    return vertex.transform_positions(pts, PROJ)


@PROPS
@given(projected_points(4))
def test_a_shared_edge_is_cut_at_the_same_point_from_both_sides(pos):
    """Triangles (a, b, c) and (b, a, d) walk their shared edge in opposite directions; the
    cut points on it must be bit-identical, or the clipped pieces would leave cracks.

    (Clip positions from a real projection: with arbitrary clip coordinates a near cut at
    ``w = 0`` can be re-clipped by a guard-band plane in one triangle and survive, through a
    neighbouring cut whose ``t`` rounds to 1, in the other; such a vertex is invalid in setup
    and never drawn, and a perspective projection cannot produce it: its near cuts have
    ``w = near``.)"""
    planes = clip.clip_planes(W, H)
    d_near = clip.plane_distances(pos, planes)[:, 0]
    assume(d_near[0] * d_near[1] < 0)  # the shared edge ab crosses the near plane
    tri = np.array([[0, 1, 2], [1, 0, 3]])
    var = np.eye(4, dtype=F32)  # a vertex on edge ab has zero weight for c and d
    new_pos, new_var, new_tri, source = clip.clip_triangles(pos[tri], var[tri], planes)

    def cuts_on_ab(k):
        # a cut on ab has weights for a and b only; a cut on a neighbouring edge whose t
        # rounds to 0 or 1 has a zero weight for a or b (it is that edge's other end)
        verts = np.unique(new_tri[source == k])
        w = new_var[verts]
        on_ab = (w[:, 0] > 0) & (w[:, 1] > 0) & (w[:, 2] == 0) & (w[:, 3] == 0)
        return {tuple(new_pos[v].tolist()) for v in verts[on_ab]}

    inside, crossing = clip.classify(pos, tri, planes)
    assume(crossing.all())
    cuts = cuts_on_ab(0), cuts_on_ab(1)
    assume(cuts[0] or cuts[1])  # (a later plane may cut the near cut away from both)
    assert cuts[0] == cuts[1]


# --- what reaches the image: nothing outside near/far, the clipped polygon's coverage ----


def clip_polygon64(poly: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman of ``(n, 4) float64`` against one plane ``p . v >= 0``."""
    out = []
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        da, db = a @ plane, b @ plane
        if da >= 0:
            out.append(a)
        if (da >= 0) != (db >= 0):
            out.append(a + (da / (da - db)) * (b - a))
    return np.array(out).reshape(-1, 4)


def window_polygon(pos_eye: np.ndarray, proj: np.ndarray, width: int, height: int):
    """Eye-space polygon -> its near/far-clipped projection, ``(m, 2)`` window pixels, image
    orientation (y down), or ``None`` when nothing is left."""
    clip_pos = np.concatenate([pos_eye, np.ones((len(pos_eye), 1))], axis=1) @ proj.astype(np.float64).T
    for plane in (NEAR_PLANE, FAR_PLANE):
        clip_pos = clip_polygon64(clip_pos, plane)
        if len(clip_pos) < 3:
            return None
    ndc = clip_pos[:, :3] / clip_pos[:, 3:]
    return np.stack([(ndc[:, 0] + 1) * width / 2, height - (ndc[:, 1] + 1) * height / 2], axis=1)


def edge_distances(poly: np.ndarray, width: int, height: int) -> np.ndarray:
    """``(H, W)``: min over the convex polygon's edges of the signed distance (px, inside > 0)."""
    px, py = (c / 256.0 for c in pixel_centres_fixed(width, height))
    area = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    s = 1.0 if area > 0 else -1.0
    dist = np.full((height, width), np.inf)
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        e = b - a
        length = np.hypot(*e)
        if length < 1e-12:
            continue
        dist = np.minimum(dist, s * (e[0] * (py - a[1]) - e[1] * (px - a[0])) / length)
    return dist


def analytic_depth(pos_eye: np.ndarray, proj: np.ndarray, width: int, height: int) -> np.ndarray:
    """``(H, W)`` window depth of the triangle's plane under each pixel centre (float64)."""
    p = proj.astype(np.float64)
    px, py = (c / 256.0 for c in pixel_centres_fixed(width, height))
    x_ndc, y_ndc = 2 * px / width - 1, 1 - 2 * py / height
    # the eye ray through the centre: (x, y, z) = -z (x_ndc / p00, y_ndc / p11, -1)
    n = np.cross(pos_eye[1] - pos_eye[0], pos_eye[2] - pos_eye[0])
    k = n @ pos_eye[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        z_eye = k / (-n[0] * x_ndc / p[0, 0] - n[1] * y_ndc / p[1, 1] + n[2])
        z_ndc = (p[2, 2] * z_eye + p[2, 3]) / (-z_eye)
    return 0.5 * z_ndc + 0.5


MARGIN_PX = 0.02  # >> snapping (1/512 px) and float32 rounding of the clipped corners (~1e-5 px)


@st.composite
def eye_triangles(draw, planar_quad=False):
    """Eye-space corners around the view frustum, some behind the eye (``z > 0``), some
    in front of the near or beyond the far plane. ``planar_quad``: four corners of a
    parallelogram ``o + u, o + v, o - u, o - v`` instead of three."""
    c = [st.floats(-3, 3, width=32), st.floats(-3, 3, width=32), st.floats(-9, 1.5, width=32)]
    if planar_quad:
        o, u, v = (np.array([draw(x) for x in c], np.float64) for _ in range(3))
        u, v = u / 2, v / 2
        pts = np.array([o + u, o + v, o - u, o - v], F32)
    else:
        pts = np.array([[draw(x) for x in c] for _ in range(3)], F32)
    # a proper triangle (not a segment or a point): area in eye space of at least 1e-3
    assume(np.linalg.norm(np.cross(pts[1] - pts[0], pts[2] - pts[0]).astype(np.float64)) > 2e-3)
    clip_pos = np.concatenate([pts, np.ones((len(pts), 1), F32)], axis=1).astype(np.float64) @ PROJ.astype(np.float64).T
    # keep away from the corner cases where float32 and float64 classify a corner differently
    assume(np.all(np.abs(clip_pos @ NEAR_PLANE) > 1e-3) and np.all(np.abs(clip_pos @ FAR_PLANE) > 1e-3))
    return pts


def perspective_render(pos_eye, idx, **state):
    state.setdefault("cull_back_faces", False)
    mesh = triangle_soup(pos_eye[idx])
    scene = sr.Scene([sr.Draw(mesh, shading="lit")], width=W, height=H, camera=np.eye(4), projection=PROJ,
                     light=PASS_THROUGH_LIGHT, **state)
    return sr.render(scene, "numpy")


@PROPS
@given(eye_triangles())
def test_crossing_near_or_far_covers_the_clipped_polygon_at_the_right_depth(pos):
    frame = perspective_render(pos, [0, 1, 2])
    poly = window_polygon(pos.astype(np.float64), PROJ, W, H)
    if poly is None:
        assert not frame.covered.any()
        return
    dist = edge_distances(poly, W, H)
    sure_in, sure_out = dist > MARGIN_PX, dist < -MARGIN_PX
    assert frame.covered[sure_in].all(), f"missing {np.argwhere(sure_in & ~frame.covered)[:5].tolist()}"
    assert not frame.covered[sure_out].any(), f"drawn from the clipped-away part: {np.argwhere(sure_out & frame.covered)[:5].tolist()}"
    cov = frame.covered
    assert np.all((frame.depth[cov] >= 0) & (frame.depth[cov] <= 1))
    want = analytic_depth(pos.astype(np.float64), PROJ, W, H)
    # snapping moves each corner by <= 1/512 px: the plane's depth moves by about
    # |grad z| / 512 (|grad z| per pixel, from the analytic plane at the neighbours; infinite
    # where a neighbour's ray misses the plane); float32 corners and cuts, and the 24-bit
    # step, add a few 1e-7
    with np.errstate(invalid="ignore"):
        steps = [np.abs(np.diff(want, axis=ax, **{end: np.take(want, [i], axis=ax)}))
                 for ax in (0, 1) for end, i in (("append", -1), ("prepend", 0))]
    grad = np.nan_to_num(np.max(steps, axis=0), nan=np.inf)
    tol = 1e-6 + 4 * grad / 512 + 2.0 / DEPTH_MAX
    err = np.abs(frame.depth.astype(np.float64) - want)
    assert np.all(err[sure_in] <= tol[sure_in]), f"depth off by {err[sure_in].max():.3g} (tolerance {tol[sure_in].min():.3g})"


@PROPS
@given(eye_triangles(planar_quad=True))
def test_a_quad_crossing_near_is_clipped_without_cracks(pos):
    """Two triangles sharing a diagonal, both clipped: inside the clipped quad every centre
    is covered exactly once (each triangle rendered alone, depth test off, and counted)."""
    halves = ([0, 1, 2], [0, 2, 3])
    alone = [perspective_render(pos, h, depth_test=False).covered for h in halves]
    count = alone[0].astype(int) + alone[1]
    assert count.max() <= 1
    together = perspective_render(pos, [0, 1, 2, 0, 2, 3])
    np.testing.assert_array_equal(together.covered, count == 1)
    poly = window_polygon(pos.astype(np.float64), PROJ, W, H)
    if poly is None:
        assert not together.covered.any()
        return
    dist = edge_distances(poly, W, H)
    assert np.all(count[dist > MARGIN_PX] == 1)
    assert np.all(count[dist < -MARGIN_PX] == 0)


@pytest.mark.parametrize("z_range, where", [((-9.0, -6.0), "beyond far"), ((-0.45, -0.1), "between the eye and near"),
                                            ((0.5, 3.0), "behind the eye"), ((-0.3, 0.4), "around the eye, inside near")])
def test_a_triangle_entirely_outside_near_or_far_draws_nothing(z_range, where):
    z0, z1 = z_range
    pos = np.array([[-2, -2, z0], [2, -2, z1], [0, 2, (z0 + z1) / 2]], F32)
    assert not perspective_render(pos, [0, 1, 2]).covered.any(), where


def test_orthographic_quad_clipped_by_near_and_far_by_hand():
    """A full-viewport quad with z_ndc = 2 x_ndc: only -0.5 <= x_ndc <= 0.5 survives.

    The cuts are exact (t = 1/4, 3/4), at window x = 2 and 6 of an 8-pixel-wide image: the
    columns 2..5 are covered, at depth 0.5 z_ndc + 0.5 = x_ndc + 0.5 (dyadic: exact).
    """
    quad = np.array([[-1, -1, -2], [1, -1, 2], [1, 1, 2], [-1, 1, -2]], F32)
    frame = sr.render(flat_scene(triangle_soup(quad[[0, 1, 2, 0, 2, 3]]), 8, 4), "numpy")
    want = np.zeros((4, 8), bool)
    want[:, 2:6] = True
    np.testing.assert_array_equal(frame.covered, want)
    x_ndc = (2 * np.arange(8) + 1) / 8 - 1
    depth = np.where(want, np.round((x_ndc + 0.5) * DEPTH_MAX) / DEPTH_MAX, 1.0).astype(F32)
    np.testing.assert_array_equal(frame.depth, depth)


# --- the guard band: x/y clipping changes no coverage ------------------------------------


@pytest.mark.parametrize("far_ndc", [100.0, 4000.0, 1e6])  # inside the 16384-px band, beyond it, far beyond
def test_a_huge_triangle_covers_what_the_unclipped_triangle_covers(far_ndc):
    """One corner far to the right (inside the guard band or beyond it): the edges through the
    viewport are those of the unclipped triangle; compared with the exact half-planes."""
    w, h = 16, 16
    pos = np.array([[-0.8, -0.9, 0], [far_ndc, -0.3, 0], [-0.7, 0.85, 0]], F32)
    frame = sr.render(flat_scene(triangle_soup(pos), w, h, cull_back_faces=False), "numpy")
    corners = np.stack([(pos[:, 0].astype(np.float64) + 1) * w / 2, h - (pos[:, 1].astype(np.float64) + 1) * h / 2], axis=1)
    dist = edge_distances(corners, w, h)
    assert frame.covered[dist > MARGIN_PX].all()
    assert not frame.covered[dist < -MARGIN_PX].any()
    assert frame.covered.sum() > 100


def test_equal_keys_of_clipped_pieces_resolve_to_the_first_piece():
    """Two winners of one pixel with the same key (pieces of one clipped triangle): the
    first stays, wherever the chunk boundary falls."""
    from softraster.pipeline.depth import first_of_equals

    pix = np.array([5, 7, 5, 9, 7])
    won = np.array([True, True, True, False, True])
    np.testing.assert_array_equal(first_of_equals(pix, won), [True, True, False, False, False])
    np.testing.assert_array_equal(first_of_equals(pix[:2], won[:2]), [True, True])  # no duplicates: unchanged
