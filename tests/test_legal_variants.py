"""Legal variants: each stage option does what it says, and the bounds admit every render of it.

The "GPU" here is the reference pipeline switched to another legal implementation's choice
(:mod:`softraster.variants`): sub-pixel bits, tie rule, clipping strategy, depth format,
set-up corners, snapping rounding, viewport formula, encoder rounding, shader precision.
For each row of the README's table "Legal behaviours the bounds cover", the figures and a
deterministic sample of random scenes rendered that way must have 0 pixels outside
:func:`~softraster.tolerance.compute_tolerance` at the matching ``subpixel_bits``.
"""

import warnings
from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import softraster as sr
from softraster import vmlib
from softraster.figures import figure_scene
from softraster.pipeline import clip, depth, output, raster, setup, shade
from softraster.testing import strategies as sst
from softraster.tolerance import VIEWPORT_ROUNDING, _snap_choices, compute_tolerance
from softraster.variants import CHOICES, REFERENCE, Variant

BITS = (8, 6, 4)
#: everything changed at once (the clipping strategy varies separately)
ALL_AT_ONCE = dict(tie_x="right", tie_y="top", depth_format="float32", setup_corners="float", snap_rounding="half-up",
                   viewport="fma", encoder_rounding="far", shader_precision="float64")

#: README table row -> the variants (at 8 bits; each test re-runs them at 6 and 4) that prove it
ROWS = {
    "sub-pixel bits": [REFERENCE],
    "tie rule": [Variant(tie_x="right"), Variant(tie_y="top"), Variant(tie_x="right", tie_y="top")],
    "clipping": [Variant(clipping="six-plane"), Variant(clipping="homogeneous")],
    "depth format": [Variant(depth_format="float32")],
    "set-up corners": [Variant(setup_corners="float")],
    "snapping rounding": [Variant(snap_rounding="half-up")],
    "viewport formula": [Variant(viewport="reciprocal"), Variant(viewport="fma"),
                         Variant(viewport="reciprocal", snap_rounding="half-up")],
    "encoder error": [Variant(encoder_rounding=r) for r in ("down", "up", "far")],
    "shader arithmetic": [Variant(shader_precision="float64")],
    "all at once": [Variant(**ALL_AT_ONCE, clipping=c) for c in CHOICES["clipping"]],
}

FIGURES_1_TO_3 = ["fig1-top", "fig2-default", "fig2-top", "fig2-bottom", "fig3-lit-front", "fig3-lit-three-quarter",
                  "fig3-lit-back", "fig3-normals-front", "fig3-normals-three-quarter", "fig3-normals-back"]
#: the Armadillo under a shear: tiny triangles with strongly varying normals
SHEARED = ("sheared-normals", "sheared-lit")
SHEAR = np.array([[1, 0.6, 0, 0], [0, 1, 0, 0], [0.3, 0, 1, 0], [0, 0, 0, 1]], np.float32)
#: the views each precision renders (320 x 180): every figure at 8 bits; at 6 and 4 (to keep
#: the run short) the cylinder's and three Armadillo views with tiny, strongly curved triangles
VIEWS = {8: FIGURES_1_TO_3 + list(SHEARED)}
VIEWS[6] = VIEWS[4] = FIGURES_1_TO_3[:4] + ["fig3-lit-three-quarter", "fig3-normals-front", "sheared-normals"]


@lru_cache(maxsize=None)
def _figure(name: str, width: int, height: int):
    """``(scene, {bits: Tolerance})`` of a figure view, or of the sheared Armadillo."""
    if name in SHEARED:
        base = figure_scene("fig3-" + name.split("-")[1] + "-three-quarter", width=width, height=height)
        d = base.draws[0]
        scene = base.replace(draws=[sr.Draw(d.mesh, SHEAR @ d.model2world, d.shading)])
    else:
        scene = figure_scene(name, width=width, height=height)
    return scene, {}


def _tolerance(scene_and_cache, bits):
    scene, cache = scene_and_cache
    if bits not in cache:
        cache[bits] = compute_tolerance(scene, bits)
    return cache[bits]


def _unexplained(scene, tol, variants):
    """``{variant description: pixels outside the bounds}`` for every variant that has some."""
    out = {}
    for v in variants:
        bad = int((~tol.admits(sr.render(scene, variant=v).color)).sum())
        if bad:
            out[v.describe()] = bad
    return out


def _at(bits, variants):
    return [replace(v, subpixel_bits=bits) for v in variants]


# ---- the bounds admit every legal variant -------------------------------------------------


def _figures_unexplained(names, bits, variants, size=(320, 180)):
    bad = {}
    for name in names:
        fig = _figure(name, *size)
        found = _unexplained(fig[0], _tolerance(fig, bits), variants)
        bad.update({f"{name}: {k}": n for k, n in found.items()})
    return bad


@pytest.mark.parametrize("bits", BITS)
@pytest.mark.parametrize("row", list(ROWS))
def test_figures_rendered_by_a_legal_variant_have_no_unexplained_pixels(row, bits):
    assert not _figures_unexplained(VIEWS[bits], bits, _at(bits, ROWS[row]))


@pytest.mark.slow
@pytest.mark.parametrize("bits", (6, 4))
def test_the_other_figures_rendered_by_every_legal_variant_at_6_and_4_bits_have_no_unexplained_pixels(bits):
    others = [n for n in VIEWS[8] if n not in VIEWS[bits]]
    assert not _figures_unexplained(others, bits, _at(bits, [v for vs in ROWS.values() for v in vs]))


@pytest.mark.slow
@pytest.mark.parametrize("bits", (8, 4))
@pytest.mark.parametrize("name", ["fig3-normals-front", "sheared-normals"])
def test_full_size_armadillo_normals_rendered_by_snapping_variants_have_no_unexplained_pixels(name, bits):
    rows = ("sub-pixel bits", "set-up corners", "snapping rounding", "viewport formula", "all at once")
    assert not _figures_unexplained([name], bits, _at(bits, [v for r in rows for v in ROWS[r]]), (1280, 720))


@st.composite
def _wild_scenes(draw):
    """Random triangles inside, across and beyond the viewport and the near plane, cameras
    inside the geometry, every GL state (as ``test_crosscheck``'s), or ``sst.scenes()``."""
    if draw(st.booleans()):
        return draw(sst.scenes())
    width, height = draw(st.sampled_from([(96, 64), (64, 64), (57, 43)]))
    draws = [sr.Draw(draw(sst.meshes(max_triangles=6, extent=draw(st.sampled_from([0.5, 2.0, 6.0])))),
                     draw(sst.affine_transforms(max_translation=1.0)), draw(st.sampled_from(["lit", "normals"])))
             for _ in range(draw(st.integers(1, 3)))]
    return sr.Scene(draws, width=width, height=height, camera=draw(sst.orbit_cameras(min_radius=0.3, max_radius=12.0)),
                    light=draw(sst.directional_lights()), clear_color=(0.2, 0.2, 0.2),
                    depth_test=draw(st.booleans()), cull_back_faces=draw(st.booleans()), srgb=draw(st.booleans()))


@pytest.mark.parametrize("bits", BITS)
def test_random_scenes_rendered_by_every_legal_variant_have_no_unexplained_pixels(bits):
    variants = _at(bits, [v for vs in ROWS.values() for v in vs])

    @settings(max_examples=25, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(scene=_wild_scenes())
    def check(scene):
        assert not _unexplained(scene, compute_tolerance(scene, bits), variants)

    check()


def test_every_variant_changes_something_on_the_figures_or_a_near_plane_scene():
    """The switches are live: each variant's frames differ from the reference's somewhere
    (colour, linear colour, depth or winning triangle), so the tests above check something."""
    scenes = [_figure(n, 320, 180)[0] for n in ("fig2-default", "fig3-normals-front", "fig3-lit-three-quarter")]
    scenes.append(_near_plane_scene())
    refs = [sr.render(s) for s in scenes]
    for v in [v for vs in ROWS.values() for v in vs if v != REFERENCE] + [Variant(subpixel_bits=4)]:
        frames = [sr.render(s, variant=v) for s in scenes]
        assert any(np.any(getattr(f, k) != getattr(r, k)) for f, r in zip(frames, refs)
                   for k in ("color", "linear", "depth", "primitive")), v.describe()


def _near_plane_scene():
    """A floor reaching behind the camera: the reference clips it at the near plane."""
    corners = np.float32([[-5, -0.5, -5], [5, -0.5, -5], [5, -0.5, 5], [-5, -0.5, 5]])
    normals = np.float32([[0, 1, 0], [0.6, 0.8, 0], [0, 0.8, 0.6], [0, 1, 0]])
    floor = sr.SimpleMeshData(corners, np.float32([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]]), normals,
                              np.uint32([0, 2, 1, 0, 3, 2]))
    return sr.Scene([sr.Draw(floor)], width=96, height=64, camera=sr.OrbitCamera(0.0, 0.1, 3.0), cull_back_faces=False)


# ---- each stage option does what it says --------------------------------------------------


def _window(x_ndc, width=2, height=2, **options):
    pos = np.zeros((len(x_ndc), 4), np.float32)
    pos[:, 0], pos[:, 3] = x_ndc, 1.0
    return setup.to_window(pos, width, height, clip.GUARD_BAND_PX, **options)


def test_snapping_rounds_exact_halves_to_even_or_up_on_the_chosen_grid():
    # width 2: x_win = x_ndc + 1 exactly; 2.5 and 3.5 steps of 1/256, half a step of 1/16, 0.1 px
    x = np.float32([2.5 / 256, 3.5 / 256, 0.5 / 16, 0.1]) - np.float32(1)
    assert _window(x).x_fix.tolist() == [2, 4, 8, 26]
    assert _window(x, snap_rounding="half-up").x_fix.tolist() == [3, 4, 8, 26]
    assert _window(x, subpixel_bits=4).x_fix.tolist() == [0, 0, 0, 32]  # 1/32 px ties to 0; 0.1 px -> 2/16
    assert _window(x, subpixel_bits=4, snap_rounding="half-up").x_fix.tolist() == [0, 0, 16, 32]
    with pytest.raises(ValueError, match="subpixel_bits"):
        _window(x, subpixel_bits=9)
    with pytest.raises(ValueError, match="snap_rounding"):
        _window(x, snap_rounding="half-odd")


def test_viewport_formulas_differ_and_stay_within_the_bounds_viewport_rounding():
    rng = np.random.default_rng(1)
    pos = rng.uniform(-3, 3, (20000, 4)).astype(np.float32)
    pos[:, 3] = rng.uniform(0.1, 20, 20000).astype(np.float32)
    width = 1280
    exact = (pos[:, 0].astype(np.float64) / pos[:, 3] + 1) * width / 2
    bound = 2.0 ** -24 * (3 * np.abs(exact - width / 2) + 2 * np.abs(exact))
    wins = {f: setup.to_window(pos, width, 720, clip.GUARD_BAND_PX, viewport=f).x_win for f in setup.VIEWPORT_FORMULAS}
    for f, x_win in wins.items():
        assert np.all(np.abs(x_win - exact) <= bound), f
    # two formulas land at most the bound's VIEWPORT_ROUNDING apart
    apart = np.abs(wins["divide"].astype(np.float64) - wins["reciprocal"])
    assert apart.max() > 0 and np.all(apart <= VIEWPORT_ROUNDING * (np.abs(exact - width / 2) + np.abs(exact)))
    assert np.any(wins["reciprocal"] != wins["fma"])


def test_snap_choices_offer_both_neighbours_only_near_a_half_way_point():
    c = np.float32([[100.5 / 256, 100.25 / 256, 3.0]])  # exactly half-way, a quarter step off, on the grid
    first, second, both = _snap_choices(c, 640.0, 8)
    assert both.tolist() == [[True, False, False]]
    assert (first[0, 0] * 256, second[0, 0] * 256) == (100, 101)
    assert first[0, 1] * 256 == 100 and first[0, 2] == 3.0
    # at 4 bits the same point is near no half-way point of the coarser grid
    assert not _snap_choices(c, 640.0, 4)[2].any()


def test_bounds_where_a_snapping_collapses_a_back_face_warn_of_nothing():
    # fig3-lit-front wound clockwise (the diagnosis's back-faces mistake): at (631, 383) one of
    # the snappings the bounds try collapses a tiny triangle to zero area, whose barycentrics
    # are then inf - inf; nothing of that may reach the user as a RuntimeWarning
    scene = figure_scene("fig3-lit-front")
    draws = [replace(d, mesh=sr.SimpleMeshData(d.mesh.positions, d.mesh.colors, d.mesh.normals,
                                               d.mesh.indices.reshape(-1, 3)[:, ::-1].ravel())) for d in scene.draws]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tol = compute_tolerance(scene.replace(draws=draws), window=(630, 632, 382, 384))
    assert np.all(tol.lower <= tol.upper)


def test_point_barycentrics_of_a_zero_area_triangle_are_non_finite_without_a_warning():
    cx, cy = np.float64([[0.0, 1.0, 2.0]]), np.float64([[0.0, 1.0, 2.0]])  # three points on a line
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        b = raster.point_barycentrics(np.float64([0.5]), np.float64([0.0]), cx, cy)
    assert np.isinf(b[0, 1:]).all() and np.isnan(b[0, 0])


def _two_triangles(corners_px):
    """Set up triangles with corners ``(T, 3, 2)`` given in pixels, image orientation."""
    xy = np.asarray(corners_px, np.float64).reshape(-1, 2)
    n = xy.shape[0]
    fix = np.rint(xy * setup.ONE).astype(np.int64)
    zeros = np.zeros(n, np.float32)
    win = setup.WindowVertices(fix[:, 0], fix[:, 1], zeros, zeros + 1, np.ones(n, bool), zeros, zeros)
    tri = np.arange(n).reshape(-1, 3)
    return setup.setup_triangles(win, tri, np.arange(tri.shape[0]), False, 8, 8)


def _owners(tris, pixels, **ties):
    """Which triangle covers each of the flat pixel indices (-1 none); fails on a double cover."""
    owner = {}
    for f in raster.rasterize(tris, 8, **ties):
        for t, p in zip(tris.seq[f.tri], f.pix):
            assert p not in owner, "a centre covered twice"
            owner[int(p)] = int(t)
    return [owner.get(p, -1) for p in pixels]


def test_tie_rule_gives_centres_on_a_shared_edge_to_one_side_or_the_other():
    # a vertical edge at x = 2.5 through the centres of column 2; triangle 0 left of it
    vertical = _two_triangles([[(0, 2), (2.5, 0), (2.5, 4)], [(2.5, 0), (5, 2), (2.5, 4)]])
    column = [2 + 8 * y for y in (1, 2, 3)]
    assert _owners(vertical, column) == [1, 1, 1]  # the right triangle's left edge owns them
    assert _owners(vertical, column, tie_x="right") == [0, 0, 0]
    # a horizontal edge at y = 2.5 through the centres of row 2; triangle 0 above it
    horizontal = _two_triangles([[(0, 2.5), (4, 2.5), (2, 0)], [(0, 2.5), (2, 5), (4, 2.5)]])
    row = [x + 8 * 2 for x in (1, 2, 3)]
    assert _owners(horizontal, row) == [0, 0, 0]  # the upper triangle's bottom edge owns them
    assert _owners(horizontal, row, tie_y="top") == [1, 1, 1]
    with pytest.raises(ValueError, match="tie rule"):
        _owners(horizontal, row, tie_y="left")


def test_clipping_strategies_choose_their_planes():
    planes = {s: clip.clip_planes(1280, 720, s) for s in clip.CLIP_STRATEGIES}
    assert np.array_equal(planes["guard-band"], clip.clip_planes(1280, 720))
    assert np.all(planes["six-plane"][2:, 3] == 1) and np.array_equal(planes["six-plane"][:2], planes["guard-band"][:2])
    # a triangle a little behind the near plane (z_ndc = -1.5 at one corner): the reference
    # clips it, a homogeneous rasterizer does not (its fragments there fail the depth test)
    pos = np.float32([[0, 0, -1.5, 1], [0.5, 0, 0, 1], [0, 0.5, 0, 1]])
    tri = np.array([[0, 1, 2]])
    assert clip.classify(pos, tri, planes["guard-band"])[1].tolist() == [True]
    assert clip.classify(pos, tri, planes["homogeneous"])[0].tolist() == [True]
    win = setup.to_window(pos, 8, 8, clip.GUARD_BAND_PX, clamp_depth=False)
    assert win.z_win[0] == np.float32(-0.25)
    bary = np.array([[1.0, 0, 0], [0, 1.0, 0], [0.25, 0.5, 0.25]])
    assert raster.depth24(bary, win.z_win[tri].repeat(3, axis=0), clip_depth=True).tolist() == [
        -1, raster.DEPTH_MAX // 2 + 1, int(np.rint(0.3125 * raster.DEPTH_MAX))]  # -0.25/4 + 0.5/2 + 0.5/4
    with pytest.raises(ValueError, match="clipping strategy"):
        clip.clip_planes(8, 8, "none")


def test_depth_formats_and_clipped_fragments():
    z = np.array([0.25, 0.5 + 2.0 ** -30, 1.0])
    bary = np.tile([1.0, 0.0, 0.0], (3, 1))
    corner = np.repeat(z.astype(np.float32)[:, None], 3, axis=1)
    d = raster.depth24(bary, corner, "float32")
    keys = depth.fragment_keys(d, np.arange(3), True, "float32")
    assert np.all(np.diff(keys.astype(np.float64)) > 0)  # nearer wins
    assert depth.depth_from_keys(keys, "float32").tolist() == z.astype(np.float32).tolist()
    cleared = depth.clear_keys(3, True, "float32")
    assert depth.depth_from_keys(cleared, "float32").tolist() == [1.0] * 3
    # a fragment clipped by depth (d = -1) never wins, depth test on or off
    for test in (True, False):
        buf = depth.clear_keys(2, test)
        won = depth.depth_test(buf, np.array([0, 1]), depth.fragment_keys(np.array([-1, 5]), np.array([0, 1]), test))
        assert won.tolist() == [False, True]
    with pytest.raises(ValueError, match="depth_format"):
        raster.depth24(bary, corner, "float16")


@given(d24=st.lists(st.integers(0, depth.DEPTH_MAX), min_size=1, max_size=20),
       seq=st.lists(st.integers(0, depth.SEQ_LIMIT - 1), min_size=20, max_size=20), depth_test=st.booleans())
def test_a_key_gives_back_its_submission_index(d24, seq, depth_test):
    """``seq_from_keys`` inverts ``fragment_keys`` (unorm24) for every depth and index a
    fragment that can win has, the depth test on and off (the Numba frames' primitives)."""
    seq = np.array(seq[:len(d24)], np.int64)
    keys = depth.fragment_keys(np.array(d24, np.int64), seq, depth_test)
    assert depth.seq_from_keys(keys, depth_test).tolist() == seq.tolist()


def test_encoder_roundings_pick_one_of_the_two_closest_codes():
    linear = np.float32([0.5, 0.2, 1.0, 0.0])  # exact codes 127.5, 51.0000008 (float32 0.2), 255, 0
    assert output.encode(linear, False).tolist() == [128, 51, 255, 0]
    assert output.encode(linear, False, "down").tolist() == [127, 51, 255, 0]
    assert output.encode(linear, False, "up").tolist() == [128, 52, 255, 0]
    assert output.encode(linear, False, "far").tolist() == [127, 52, 255, 0]
    srgb = 255 * output.linear_to_srgb(linear)
    near, far = output.encode(linear, True), output.encode(linear, True, "far")
    assert np.all(np.abs(far - srgb) < 1) and np.all((far != near) | (np.floor(srgb) == srgb))
    with pytest.raises(ValueError, match="encoder rounding"):
        output.encode(linear, True, "stochastic")


def test_float64_shading_keeps_float64_until_the_output_clamp():
    bary = np.array([[0.2, 0.3, 0.5]])
    inv_w = np.float32([[1.0, 0.5, 0.25]])
    assert shade.perspective_weights(bary, inv_w).dtype == np.float32
    w64 = shade.perspective_weights(bary, inv_w, np.float64)
    assert w64.dtype == np.float64 and abs(w64.sum() - 1) < 1e-15
    corners = np.float32([[[0.2, 0.4, 0.6, 0, 0, 1], [0.9, 0.1, 0.3, 0, 1, 0], [0.5, 0.5, 0.5, 1, 0, 0]]])
    v = shade.interpolate(w64, corners.astype(np.float64))
    lit = shade.shade_lit(v[:, :3], v[:, 3:], sr.DirectionalLight())
    assert v.dtype == lit.dtype == np.float64 and output.clamp01(lit).dtype == np.float32


def test_set_up_corners_float_uses_the_unsnapped_corners():
    frags = raster.Fragments(np.zeros(1, np.int64), np.array([8 * 1 + 1]), np.zeros((1, 3), np.int64))  # centre (1.5, 1.5)
    b = raster.barycentrics_at(frags, 8, np.array([[0.0, 3.0, 0.0]]), np.array([[0.0, 0.0, 3.0]]))
    assert b.tolist() == [[0.0, 0.5, 0.5]]


# ---- the variant set ----------------------------------------------------------------------


def test_the_reference_variant_is_the_reference_bit_for_bit():
    scene = _figure("fig3-normals-front", 320, 180)[0]
    ref, same = sr.render(scene), sr.render(scene, variant=Variant())
    for k in ("color", "linear", "depth", "primitive"):
        assert np.array_equal(getattr(ref, k), getattr(same, k)), k
    assert Variant().is_reference and Variant().describe() == "reference"
    assert Variant(subpixel_bits=4, tie_x="right").describe() == "subpixel_bits=4, tie_x=right"


def test_variants_are_checked_and_only_the_numpy_backend_takes_them():
    with pytest.raises(ValueError, match="tie_x must be one of"):
        Variant(tie_x="middle")
    with pytest.raises(ValueError, match="subpixel_bits"):
        Variant(subpixel_bits=12)
    scene = sr.Scene([], width=8, height=8)
    with pytest.raises(TypeError, match="backend 'numba' has no option 'variant'"):
        sr.render(scene, "numba", variant=Variant(subpixel_bits=4))
