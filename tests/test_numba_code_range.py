"""The Numba twin of the bounds' candidate shading gives ``tolerance._code_range``'s bits.

Every batch that ``tolerance._fragments`` yields is shaded by both (all of its fragments, a
superset of any pass's candidates), and ``(umin, umax)`` must agree as bit patterns: the
figures at 160 x 90 (lit and normals shaders, sRGB on and off, 4, 6 and 8 sub-pixel bits),
draws of the roll, pieces of triangles the near plane clips, Hypothesis-made scenes, and batches whose window positions are moved onto
the snapping grid's half-way points (all 64 snappings reachable), onto one line or one point
(float corners and snappings that collapse the triangle).
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from softraster import tolerance
from softraster.assets import assets_dir
from softraster.figures import figure_scene
from softraster.mesh import SimpleMeshData
from softraster.pipeline import output
from softraster.scene import Draw, OrbitCamera, Scene
from softraster.testing import strategies

F32 = np.float32
HAVE_ARMADILLO = (assets_dir() / "Armadillo.comp3811bin").exists()
W, H = 160, 90


def code_range(*args):
    from softraster.backends import numba_bounds_shade

    return numba_bounds_shade.code_range(*args)


def assert_same_ranges(scene, batch, bits):
    cand = np.ones(batch.frags.tri.shape[0], dtype=bool)
    expected = tolerance._code_range(scene, batch, cand, bits)
    actual = code_range(scene, batch, cand, bits)
    for name, e, a in zip(("umin", "umax"), expected, actual):
        assert a.dtype == e.dtype == np.float64 and a.shape == e.shape
        np.testing.assert_array_equal(a.view(np.uint64), e.view(np.uint64), err_msg=name)
    return cand.size


def check_scene(scene, bits):
    """Compare every batch of ``scene``; the number of fragments compared."""
    return sum(assert_same_ranges(scene, bt, bits) for bt in tolerance._fragments(scene, bits))


@pytest.mark.parametrize("name", ["fig1-top", "fig2-default", "fig2-top", "fig2-bottom"])
@pytest.mark.parametrize("bits", [4, 6, 8])
@pytest.mark.parametrize("srgb", [True, False])
def test_cylinder_figures(name, bits, srgb):
    assert check_scene(replace(figure_scene(name, width=W, height=H), srgb=srgb), bits) > 100


@pytest.mark.skipif(not HAVE_ARMADILLO, reason="assets/Armadillo.comp3811bin not present")
@pytest.mark.parametrize("shading", ["lit", "normals"])
@pytest.mark.parametrize("view", ["front", "three-quarter", "back"])
@pytest.mark.parametrize("bits, srgb", [(8, True), (4, False), (6, True)])
def test_armadillo_figures(shading, view, bits, srgb):
    scene = replace(figure_scene(f"fig3-{shading}-{view}", width=W, height=H), srgb=srgb)
    assert check_scene(scene, bits) > 1000


@pytest.mark.skipif(not HAVE_ARMADILLO, reason="assets/Armadillo.comp3811bin not present")
@pytest.mark.parametrize("bits", [4, 8])
def test_roll_draws(bits):
    scene = figure_scene("fig4-roll", width=W, height=H)
    scene = replace(scene, draws=scene.draws[::57])  # a spread of near and far Armadillos (0.02 px triangles)
    assert check_scene(scene, bits) > 50


@pytest.mark.parametrize("name, radius", [("fig2-default", 2.5), ("fig3-lit-front", 0.2)])
def test_near_plane_pieces(name, radius):
    """A camera inside the near distance of the mesh: fragments of the pieces clipping made
    (their corners' attributes are the clipper's, their margins the wider ones)."""
    scene = replace(figure_scene(name, width=W, height=H), camera=OrbitCamera(0.3, 0.2, radius))
    pieces = 0
    for bt in tolerance._fragments(scene, 8):
        assert_same_ranges(scene, bt, 8)
        pieces += np.count_nonzero(np.any(bt.tris.tri[bt.frags.tri] >= bt.geom.vs.pos_clip.shape[0], axis=1))
    assert pieces > 100


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(strategies.scenes(), st.sampled_from([4, 6, 8]))
def test_random_scenes(scene, bits):
    check_scene(scene, bits)


def _moved(batch, x_win=None, y_win=None):
    """``batch`` with its draw's unsnapped window positions replaced (the snapped corners,
    and so the fragments, stay): both twins read the same inputs, however odd."""
    win = batch.geom.win
    win = replace(win, x_win=win.x_win if x_win is None else x_win, y_win=win.y_win if y_win is None else y_win)
    return replace(batch, geom=replace(batch.geom, win=win))


def _half_way(c_win, bits):
    """Each coordinate moved onto the nearest half-way point of the ``bits`` grid (float32)."""
    grid = float(1 << bits)
    return ((np.floor(c_win.astype(np.float64) * grid) + 0.5) / grid).astype(F32)


@pytest.mark.parametrize("bits", [4, 8])
def test_every_snapping_and_collapses(bits):
    scene = figure_scene("fig2-default", width=W, height=H)
    n_cases = 0
    for bt in tolerance._fragments(scene, bits):
        x, y = bt.geom.win.x_win, bt.geom.win.y_win
        hx, hy = _half_way(x, bits), _half_way(y, bits)
        _, _, both = tolerance._snap_choices(hx[bt.tris.tri], scene.width / 2, bits)
        assert both.all()  # every coordinate has two choices: 64 snappings per fragment
        n_cases += assert_same_ranges(scene, _moved(bt, hx, hy), bits)
        # all corners on one vertical line or in one point: the float corners' weights are
        # not finite (shaded as NaN, clamped to 0) and every snapping that keeps the line collapses
        n_cases += assert_same_ranges(scene, _moved(bt, np.full_like(x, hx[0])), bits)
        n_cases += assert_same_ranges(scene, _moved(bt, np.full_like(x, hx[0]), np.full_like(y, hy[0])), bits)
        # one coordinate at a half-way point, the others where they were
        n_cases += assert_same_ranges(scene, _moved(bt, np.where(np.arange(x.size) % 3 == 0, hx, x)), bits)
    assert n_cases > 1000


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(strategies.scenes(max_draws=1), st.sampled_from([4, 6, 8]), st.integers(0, 2**32 - 1))
def test_random_half_way_corners(scene, bits, seed):
    """Random scenes with a random share of their window coordinates on half-way points
    (and some corners made to coincide)."""
    rng = np.random.default_rng(seed)
    for bt in tolerance._fragments(scene, bits):
        x, y = bt.geom.win.x_win.copy(), bt.geom.win.y_win.copy()
        pick = rng.random(x.size) < 0.5
        x[pick] = _half_way(x, bits)[pick]
        pick = rng.random(y.size) < 0.5
        y[pick] = _half_way(y, bits)[pick]
        same = rng.random(x.size) < 0.2
        x[same], y[same] = x[0], y[0]
        assert_same_ranges(scene, _moved(bt, x, y), bits)


def test_signed_zeros():
    """Normals of x = -0.0 or +0.0: the red channel is -0.0 where every weight is positive
    and +0.0 where one is negative, so which of two equal zeros the minimum keeps shows (the
    newer, as ``np.minimum`` does). The window x positions are moved off the snapped ones, so
    the snapped and float-corner weights of one fragment differ in sign."""
    rng = np.random.default_rng(5)
    n = 300
    pos = rng.uniform(-1.5, 1.5, (3 * n, 3)).astype(F32)
    pos[:, 2] = 0
    nrm = np.tile(np.array([-0.0, -1.0, -0.0], F32), (3 * n, 1))
    nrm[rng.random(3 * n) < 0.5, 0] = 0.0
    scene = Scene([Draw(SimpleMeshData(pos, np.full((3 * n, 3), 0.5, F32), nrm), shading="normals")], width=40,
                  height=24, camera=OrbitCamera(0.0, 0.0, 3.0), cull_back_faces=False)
    negative_zeros = 0
    for bt in tolerance._fragments(scene, 8):
        moved = _moved(bt, (bt.geom.win.x_win + rng.uniform(-1, 1, bt.geom.win.x_win.size)).astype(F32))
        for batch in (bt, moved):
            assert_same_ranges(scene, batch, 8)
            umin, _ = tolerance._code_range(scene, batch, np.ones(batch.frags.tri.size, dtype=bool), 8)
            negative_zeros += np.count_nonzero((umin[:, 0] == 0) & np.signbit(umin[:, 0]))
    assert negative_zeros > 100


@lru_cache(maxsize=None)
def _running_range():
    """A compiled loop of the kernels' ``_keep`` over ``(N,) float32`` colours: ``(lo, hi)``."""
    from numba import njit

    from softraster.backends.numba_bounds_shade import _keep

    @njit
    def running(c, knee):
        k_lo, k_hi, c_lo, c_hi = np.float32(np.inf), np.float32(-np.inf), np.float32(0.0), np.float32(0.0)
        for i in range(c.shape[0]):
            k_lo, c_lo, k_hi, c_hi = _keep(c[i], knee, k_lo, c_lo, k_hi, c_hi)
        return c_lo, c_hi

    return running


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(-12, 12), min_size=1, max_size=8), st.booleans())
def test_running_range_across_the_srgb_knee(steps, negative_zero):
    """The kernels' running minimum and maximum (by ``code_key``) keep the colour whose exact
    code ``widen``'s ``np.minimum`` / ``np.maximum`` keep, for colours within a few float32
    steps of the sRGB branch point, where the exact code is not increasing in the colour,
    and for zeros of both signs."""
    from softraster.backends.numba_bounds_shade import knee_keys

    running = _running_range()
    knee = int(F32(0.0031308).view(np.uint32))
    c = (knee + np.array(steps)).astype(np.uint32).view(F32)
    if negative_zero:
        c = np.where(np.array(steps) % 3 == 0, F32(0.0), c)
        c[::2] = np.where(c[::2] == 0, F32(-0.0), c[::2])
    for srgb in (True, False):
        umin, umax = np.full((1, 3), np.inf), np.full((1, 3), -np.inf)
        for value in c:
            u = output.exact_codes(np.full((1, 3), value, F32), srgb)
            umin, umax = np.minimum(umin, u), np.maximum(umax, u)
        c_lo, c_hi = running(c, knee_keys(srgb))
        assert output.exact_codes(np.full((1, 3), c_lo, F32), srgb).view(np.uint64)[0, 0] == umin.view(np.uint64)[0, 0]
        assert output.exact_codes(np.full((1, 3), c_hi, F32), srgb).view(np.uint64)[0, 0] == umax.view(np.uint64)[0, 0]


def test_code_key_orders_like_exact_codes():
    """The kernels compare colours by ``code_key``: it must order as ``output.exact_codes``
    does, across the sRGB branch point (where the exact code steps down) and elsewhere."""
    from numba import njit

    from softraster.backends.numba_bounds_shade import code_key, knee_keys

    @njit
    def keys(c, knee):
        out = np.empty(c.shape[0], np.float32)
        for i in range(c.shape[0]):
            out[i] = code_key(c[i], knee)
        return out

    knee = int(F32(0.0031308).view(np.uint32))
    rng = np.random.default_rng(1)
    bits = np.concatenate([np.arange(knee - 200, knee + 200), rng.integers(0, int(F32(1.0).view(np.uint32)) + 1, 200_000),
                           np.float32([0.0, -0.0, 1.0]).view(np.uint32)]).astype(np.uint32)
    c = bits.view(F32)
    for srgb in (True, False):
        exact, key = output.exact_codes(c, srgb), keys(c, knee_keys(srgb))
        assert np.array_equal(np.argsort(exact, kind="stable"), np.argsort(key, kind="stable"))
        assert np.array_equal(exact[:, None] == exact[None, :400], key[:, None] == key[None, :400])  # ties alike
    assert knee_keys(True).shape[1] > 10 and knee_keys(False).shape == (2, 0)
    # the step down is there: the reason the kernels cannot compare colours as floats
    step = output.exact_codes(np.arange(knee - 1, knee + 1, dtype=np.uint32).view(F32), True)
    assert step[1] < step[0]


def test_threads():
    """Candidates shaded on several threads (disjoint ranges) give the same bits."""
    scene = figure_scene("fig2-default", width=480, height=270)
    n = 0
    for bt in tolerance._fragments(scene, 8):
        cand = np.ones(bt.frags.tri.shape[0], dtype=bool)
        expected = tolerance._code_range(scene, bt, cand, 8)
        actual = code_range(scene, bt, cand, 8, 3)
        for e, a in zip(expected, actual):
            np.testing.assert_array_equal(a.view(np.uint64), e.view(np.uint64))
        n += cand.size
    assert n > 3 * 4096  # (enough for three threads)
