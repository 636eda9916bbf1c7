"""Coverage properties of the rasterizer (``docs/PIPELINE.md`` steps 5-7), with Hypothesis.

Triangles are drawn as integer fixed-point corners in image orientation (256 steps per
pixel, y down; ``softraster.testing.strategies``) and placed with the identity camera and
projection, so the pipeline snaps them back to exactly those integers (checked below).
Coverage can then be decided independently with exact integer arithmetic.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import softraster as sr
from softraster import vmlib
from softraster.pipeline import setup
from softraster.testing import fixed_to_ndc, flat_scene, pixel_centres_fixed, pixels_to_ndc, triangle_soup
from softraster.testing import strategies as sst

F32 = np.float32
PROPS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])


def ndc_mesh(tris_fix: np.ndarray, width: int, height: int, z=0.0, colors=None) -> sr.SimpleMeshData:
    """``(T, 3, 2)`` fixed-point triangles -> a soup in NDC (identity camera and projection)."""
    flat = np.asarray(tris_fix, np.int64).reshape(-1, 2)
    xy = fixed_to_ndc(flat[:, 0], flat[:, 1], width, height)
    zs = np.broadcast_to(np.asarray(z, F32), (xy.shape[0],))
    return triangle_soup(np.concatenate([xy, zs[:, None]], axis=1), colors)


def render_fixed(tris_fix, width, height, z=0.0, **state) -> sr.Frame:
    state.setdefault("cull_back_faces", False)
    return sr.render(flat_scene(ndc_mesh(tris_fix, width, height, z), width, height, **state), "numpy")


def orient(p, q, r, px, py):
    """Doubled signed area of ``(p, q, (px, py))`` in y-down coordinates (int64 arrays)."""
    return (q[0] - p[0]) * (py - p[1]) - (q[1] - p[1]) * (px - p[0])


def oracle_coverage(tri, width, height) -> np.ndarray:
    """``(H, W) bool``: llvmpipe's tie rule, from its geometric definition.

    A centre is covered if it is strictly inside, or on an edge that owns its centres: a
    *bottom* edge (horizontal, the third corner above it in the image) or a *left* edge (not
    horizontal, the triangle's interior on its +x side). (Direct3D's top-left rule with GL's
    window y counted downwards.) Written from scratch, without the
    rasterizer's winding bookkeeping: each edge's function is signed so that the third
    corner is positive.
    """
    px, py = pixel_centres_fixed(width, height)
    a, b, c = (tuple(int(v) for v in p) for p in tri)
    if orient(a, b, c, *c) == 0:
        return np.zeros((height, width), bool)
    covered = np.ones((height, width), bool)
    for p, q, r in ((a, b, c), (b, c, a), (c, a, b)):
        s = 1 if orient(p, q, r, *r) > 0 else -1
        g = s * orient(p, q, r, px, py)
        if q[1] == p[1]:
            owns = r[1] < p[1]  # bottom edge: the triangle lies above it (y down)
        else:
            owns = s * -(q[1] - p[1]) > 0  # dg/dx > 0: the interior is to the right: a left edge
        covered &= (g > 0) | ((g == 0) & owns)
    return covered


def closed_inside(tri, width, height) -> np.ndarray:
    """Centres inside the closed triangle (boundary included)."""
    px, py = pixel_centres_fixed(width, height)
    a, b, c = (tuple(int(v) for v in p) for p in tri)
    s = 1 if orient(a, b, c, *c) > 0 else -1
    return (s * orient(a, b, c, px, py) >= 0) & (s * orient(b, c, a, px, py) >= 0) & (s * orient(c, a, b, px, py) >= 0)


def on_segment(p, q, width, height) -> np.ndarray:
    """Centres exactly on the closed segment ``pq``."""
    px, py = pixel_centres_fixed(width, height)
    p, q = tuple(int(v) for v in p), tuple(int(v) for v in q)
    line = orient(p, q, p, px, py) == 0
    return (line & (px >= min(p[0], q[0])) & (px <= max(p[0], q[0]))
            & (py >= min(p[1], q[1])) & (py <= max(p[1], q[1])))


def check_tiling(tris, outer_edges, width, height):
    """No gaps, no double hits: each centre strictly inside the union is covered exactly once.

    ``tris`` tile a polygon whose boundary is ``outer_edges``. Each triangle is rendered
    alone (depth test off) and the masks are counted; the union rendered in one draw must be
    their OR, with each pixel won by the one triangle that covers it.
    """
    alone = np.array([render_fixed([t], width, height, depth_test=False).covered for t in tris])
    count = alone.sum(axis=0)
    assert count.max() <= 1, f"double hit at {np.argwhere(count > 1)[:5].tolist()}"
    in_union = np.any([closed_inside(t, width, height) for t in tris], axis=0)
    on_boundary = np.any([on_segment(p, q, width, height) for p, q in outer_edges], axis=0)
    interior = in_union & ~on_boundary
    assert np.all(count[interior] == 1), f"gap at {np.argwhere(interior & (count == 0))[:5].tolist()}"
    assert np.all(count[~in_union] == 0)
    together = render_fixed(tris, width, height)
    np.testing.assert_array_equal(together.covered, count == 1)
    np.testing.assert_array_equal(together.primitive, np.where(count == 1, np.argmax(alone, axis=0), -1))


# --- the strategies' promise: the pipeline snaps the NDC back to the chosen integers -----


@PROPS
@given(sst.image_sizes.flatmap(lambda s: st.tuples(st.just(s), sst.fixed_point_triangles(*s, margin_px=32))))
def test_fixed_point_corners_snap_back_exactly(args):
    (w, h), tri = args
    xy = fixed_to_ndc(tri[:, 0], tri[:, 1], w, h)
    pos_clip = np.concatenate([xy, np.zeros((3, 1), F32), np.ones((3, 1), F32)], axis=1)
    win = setup.to_window(pos_clip, w, h, 16384)
    np.testing.assert_array_equal(win.x_fix, tri[:, 0])
    np.testing.assert_array_equal(win.y_fix, tri[:, 1])


@PROPS
@given(sst.image_sizes.flatmap(lambda s: st.tuples(st.just(s), sst.fixed_point_triangles(*s, grid=1))),
       st.lists(st.floats(-0.45, 0.45), min_size=6, max_size=6), st.booleans())
def test_off_grid_corners_snap_to_the_nearest_step(args, frac, past_half):
    """Corners ``(X + f) / 256`` px with ``|f| <= 0.45`` snap to ``X``; with ``f`` moved past
    one half (``f +- 1/2 -> f +- 1`` rounds away) they snap to the neighbouring step. Coverage
    is then that of the rounded triangle."""
    (w, h), tri = args
    f = np.array(frac).reshape(3, 2)
    want = tri.copy()
    if past_half:  # 0.55 .. 0.95 of a step: rounds to X + 1 (or X - 1 for negative offsets)
        f = f + np.where(f >= 0, 0.5, -0.5) + np.where(f >= 0, 0.05, -0.05)
        want = tri + np.where(f >= 0, 1, -1)
    x = (tri[:, 0] + f[:, 0]) / 256.0
    y = (tri[:, 1] + f[:, 1]) / 256.0
    xy = pixels_to_ndc(x, y, w, h)
    pos_clip = np.concatenate([xy, np.zeros((3, 1), F32), np.ones((3, 1), F32)], axis=1)
    win = setup.to_window(pos_clip, w, h, 16384)
    np.testing.assert_array_equal(np.stack([win.x_fix, win.y_fix], axis=1), want)
    got = sr.render(flat_scene(triangle_soup(np.concatenate([xy, np.zeros((3, 1), F32)], axis=1)), w, h,
                               cull_back_faces=False), "numpy").covered
    np.testing.assert_array_equal(got, oracle_coverage(want, w, h))


# --- coverage against the independent tie-rule oracle ------------------------------------


@settings(PROPS, max_examples=50)
@given(sst.image_sizes.flatmap(lambda s: st.tuples(st.just(s), sst.fixed_point_triangles(*s))))
def test_coverage_is_the_tie_rule(args):
    (w, h), tri = args
    got = render_fixed([tri], w, h).covered
    np.testing.assert_array_equal(got, oracle_coverage(tri, w, h))


# --- shared edges and fans: every centre exactly once ------------------------------------


@PROPS
@given(sst.image_sizes.flatmap(lambda s: st.tuples(st.just(s), sst.edge_pairs(*s))))
def test_triangles_sharing_an_edge_cover_each_centre_once(args):
    (w, h), pair = args
    (a, b, c), (_, _, d) = pair
    check_tiling(list(pair), [(b, c), (c, a), (a, d), (d, b)], w, h)


@PROPS
@given(sst.image_sizes.flatmap(lambda s: st.tuples(st.just(s), sst.fans(*s))))
def test_a_fan_around_an_inner_vertex_covers_each_centre_once(args):
    (w, h), (centre, ring) = args
    n = len(ring)
    tris = [np.array([centre, ring[i], ring[(i + 1) % n]]) for i in range(n)]
    check_tiling(tris, [(ring[i], ring[(i + 1) % n]) for i in range(n)], w, h)


# --- invariances -------------------------------------------------------------------------


@PROPS
@given(sst.image_sizes.flatmap(lambda s: st.tuples(st.just(s), sst.fixed_point_triangles(*s),
                                                   st.lists(st.floats(-0.99, 0.99), min_size=3, max_size=3))))
def test_rotating_the_vertex_order_changes_nothing(args):
    (w, h), tri, z = args
    base = render_fixed([tri], w, h, z=z)
    turned = render_fixed([tri[[1, 2, 0]]], w, h, z=np.array(z)[[1, 2, 0]])
    np.testing.assert_array_equal(turned.covered, base.covered)
    # depth = b0 z0 + b1 z1 + b2 z2 in float64, summed in another order: the sums may differ
    # in the last bit, which can move a value across a 24-bit rounding boundary (one step)
    assert np.max(np.abs(turned.depth.astype(np.float64) - base.depth), initial=0) <= 1.5 / (2**24 - 1)


@PROPS
@given(sst.image_sizes.flatmap(lambda s: st.tuples(st.just(s), sst.fixed_point_triangles(*s))))
def test_reversing_the_winding_with_culling_off_changes_nothing(args):
    (w, h), tri = args
    base = render_fixed([tri], w, h).covered
    np.testing.assert_array_equal(render_fixed([tri[[0, 2, 1]]], w, h).covered, base)
    # and with culling on, exactly one of the two windings is drawn
    on = [render_fixed([t], w, h, cull_back_faces=True).covered for t in (tri, tri[[0, 2, 1]])]
    assert not (on[0].any() and on[1].any())
    np.testing.assert_array_equal(on[0] | on[1], base)


@st.composite
def shifted_triangles(draw, sizes):
    """A triangle inside the viewport and a whole-pixel shift ``(k, l)`` keeping it inside."""
    w, h = draw(sizes)
    tri = draw(sst.fixed_point_triangles(w, h, margin_px=0))
    one = 256
    k = draw(st.integers(-(int(tri[:, 0].min()) // one), (w * one - int(tri[:, 0].max())) // one))
    l_ = draw(st.integers(-(int(tri[:, 1].min()) // one), (h * one - int(tri[:, 1].max())) // one))
    return (w, h), tri, k, l_


@PROPS
@given(shifted_triangles(st.sampled_from([(16, 16), (32, 16), (16, 8), (64, 32)])))
def test_translating_by_whole_pixels_shifts_coverage_exactly_via_model2world(args):
    """Power-of-two sizes: the corners' NDC ``(X - 128 W) / (128 W)`` are dyadic rationals
    with small numerators, and so is the NDC shift ``2k/W = 256k / (128 W)``; the vertex
    stage's sum, the divide by ``w = 1``, ``x + 1``, ``* W/2`` and ``* 256`` are then all
    exact in float32, so the snapped corners move by exactly ``256 k`` steps."""
    (w, h), tri, k, l_ = args
    base = render_fixed([tri], w, h)
    mesh = ndc_mesh([tri], w, h)
    model = vmlib.make_translation((2.0 * k / w, -2.0 * l_ / h, 0.0))  # image y is down: GL y shift is -l
    moved = sr.render(flat_scene(sr.Draw(mesh, model2world=model), w, h, cull_back_faces=False), "numpy")
    assert moved.covered.sum() == base.covered.sum()
    np.testing.assert_array_equal(moved.covered, np.roll(base.covered, (l_, k), axis=(0, 1)))


@PROPS
@given(shifted_triangles(sst.image_sizes))
def test_translating_by_whole_pixels_shifts_coverage_exactly_any_size(args):
    """Any size: the shifted corners are given in fixed point (``X + 256k``), which the
    pipeline snaps back to exactly (see ``test_fixed_point_corners_snap_back_exactly``)."""
    (w, h), tri, k, l_ = args
    base = render_fixed([tri], w, h)
    moved = render_fixed([tri + np.array([256 * k, 256 * l_])], w, h)
    assert moved.covered.sum() == base.covered.sum()
    np.testing.assert_array_equal(moved.covered, np.roll(base.covered, (l_, k), axis=(0, 1)))


# --- non-finite vertices -----------------------------------------------------------------


# inf * 0 in the vertex stage's matrix product is NaN (the triangle is then dropped, as it
# should be); NumPy warns about it, which is not what this test is about
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
@PROPS
@given(
    sst.image_sizes.flatmap(lambda s: st.tuples(st.just(s), sst.fixed_point_triangles(*s), sst.fixed_point_triangles(*s))),
    st.integers(0, 2), st.integers(0, 2), st.sampled_from([np.nan, np.inf, -np.inf]),
    st.sampled_from(["good first", "bad first", "separate draws", "indexed, shared corners"]),
)
def test_a_non_finite_vertex_drops_its_triangle_and_nothing_else(args, corner, coord, bad_value, layout):
    (w, h), good, other = args
    good_mesh = ndc_mesh([good], w, h, colors=(0.0, 1.0, 0.0))
    bad_mesh = ndc_mesh([other], w, h, colors=(1.0, 0.0, 0.0))
    bad_pos = bad_mesh.positions.copy()
    bad_pos[corner, coord] = bad_value
    bad_mesh = sr.SimpleMeshData(bad_pos, bad_mesh.colors, bad_mesh.normals)
    want = sr.render(flat_scene(good_mesh, w, h, cull_back_faces=False), "numpy")
    if layout == "separate draws":
        draws, good_seq = [bad_mesh, good_mesh], 1
    elif layout == "indexed, shared corners":
        # the bad triangle reuses two of the good one's vertices: they must still be drawn
        pos = np.concatenate([good_mesh.positions, bad_pos[corner:corner + 1]])
        col = np.concatenate([good_mesh.colors, [[1.0, 0.0, 0.0]]]).astype(F32)
        idx = np.array([0, 3, 1, 0, 1, 2], np.uint32)  # (0, bad, 1) then the good (0, 1, 2)
        draws, good_seq = [sr.SimpleMeshData(pos, col, np.tile(F32([0, 0, 1]), (4, 1)), idx)], 1
    else:
        pos = [good_mesh.positions, bad_pos] if layout == "good first" else [bad_pos, good_mesh.positions]
        col = [good_mesh.colors, bad_mesh.colors] if layout == "good first" else [bad_mesh.colors, good_mesh.colors]
        draws = [sr.SimpleMeshData(np.concatenate(pos), np.concatenate(col), np.tile(F32([0, 0, 1]), (6, 1)))]
        good_seq = 0 if layout == "good first" else 1
    got = sr.render(flat_scene(draws, w, h, cull_back_faces=False), "numpy")
    np.testing.assert_array_equal(got.color, want.color)
    np.testing.assert_array_equal(got.linear, want.linear)
    np.testing.assert_array_equal(got.depth, want.depth)
    np.testing.assert_array_equal(got.primitive, np.where(want.covered, good_seq, -1))


@PROPS
@given(sst.image_sizes.flatmap(lambda s: st.tuples(st.just(s), st.lists(sst.fixed_point_triangles(*s), min_size=1,
                                                                          max_size=4))),
       st.integers(-700, 700))
def test_narrowing_wide_rows_tests_the_same_centres(args, slack):
    """The rasterizer's narrowing of wide rows to the columns the edges admit (with the
    tolerance model's slack too) yields the same fragments as testing every centre of the box."""
    from softraster.pipeline import raster

    (w, h), tris = args
    x, y = (np.array([t[:, k] for t in tris], np.int64) for k in (0, 1))
    area2 = setup.doubled_area(x, y)
    tri = np.arange(3 * len(tris)).reshape(-1, 3)
    setup.swap_corners(area2 < 0, tri, x, y)
    box = setup.pixel_bbox(x, y, w, h)
    keep = (area2 != 0) & (box[:, 0] <= box[:, 1]) & (box[:, 2] <= box[:, 3])  # (as setup_triangles keeps them)
    t = setup.Triangles(tri[keep], np.arange(len(tris))[keep], x[keep], y[keep], np.abs(area2[keep]), box[keep])
    slacks = np.full((len(t), 3), slack, np.int64)

    def fragments(narrow_width, with_slack):
        saved, raster.NARROW_WIDTH = raster.NARROW_WIDTH, narrow_width
        try:
            frags = list(raster.rasterize(t, w, slack=slacks if with_slack else None))
        finally:
            raster.NARROW_WIDTH = saved
        return [np.concatenate([getattr(f, k) for f in frags] + [empty]) for k, empty in
                (("tri", np.zeros(0, np.int64)), ("pix", np.zeros(0, np.int64)), ("edge", np.zeros((0, 3), np.int64)))]

    for with_slack in (False, True):
        for every, narrowed in zip(fragments(1 << 40, with_slack), fragments(0, with_slack)):
            np.testing.assert_array_equal(narrowed, every)
