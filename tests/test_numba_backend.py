"""The Numba backend gives frames bit-identical to the NumPy reference's.

Every test renders the same scene with both backends and compares colour, linear colour (bit
patterns, so -0.0 and +0.0 differ), depth (bit patterns) and the winning primitive of every
pixel: figures 1-4 (figure 4 on a subset of its draws: the reference takes seconds per frame
of 400 Armadillos), and Hypothesis-made scenes that cross the viewport, the guard band and
the near plane, with every GL state, soup and indexed meshes, both shaders and draws that tie
in depth.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import softraster as sr
from softraster import vmlib
from softraster.assets import assets_dir
from softraster.figures import FIGURES, figure_scene
from softraster.mesh import SimpleMeshData, to_indexed, to_soup
from softraster.pipeline import clip
from softraster.pipeline.render import STAGES, StageTimer, render_numpy
from softraster.scene import Draw, DirectionalLight, OrbitCamera, Scene

F32 = np.float32
HAVE_ARMADILLO = (assets_dir() / "Armadillo.comp3811bin").exists()


def numba_render(scene, **kw):
    from softraster.backends import numba_backend

    return numba_backend.render(scene, **kw)


def assert_same_frame(expected: sr.Frame, actual: sr.Frame):
    """Bit-identical frames: colour, linear colour and depth as bit patterns, primitives."""
    assert actual.color.dtype == expected.color.dtype and actual.color.shape == expected.color.shape
    np.testing.assert_array_equal(actual.color, expected.color, err_msg="color")
    assert actual.linear.dtype == expected.linear.dtype == F32
    np.testing.assert_array_equal(actual.linear.view(np.uint32), expected.linear.view(np.uint32), err_msg="linear")
    assert actual.depth.dtype == expected.depth.dtype == F32
    np.testing.assert_array_equal(actual.depth.view(np.uint32), expected.depth.view(np.uint32), err_msg="depth")
    assert actual.primitive.dtype == expected.primitive.dtype
    np.testing.assert_array_equal(actual.primitive, expected.primitive, err_msg="primitive")
    np.testing.assert_array_equal(actual.draw_offsets, expected.draw_offsets)


def check(scene: Scene):
    expected = render_numpy(scene)
    actual = numba_render(scene)
    assert_same_frame(expected, actual)
    return expected


# ---- the figures ---------------------------------------------------------------------------

CYLINDER_VIEWS = [name for name in FIGURES if name.startswith(("fig1", "fig2"))]
ARMADILLO_VIEWS = [name for name in FIGURES if name.startswith("fig3")]
needs_armadillo = pytest.mark.skipif(not HAVE_ARMADILLO, reason="assets/Armadillo.comp3811bin is missing")


@pytest.mark.parametrize("mode", ["indexed", "soup"])
@pytest.mark.parametrize("name", CYLINDER_VIEWS)
def test_cylinder_figures(name, mode):
    frame = check(figure_scene(name, mode))
    assert frame.covered.sum() > 10_000


@needs_armadillo
@pytest.mark.parametrize("name", ARMADILLO_VIEWS)
def test_armadillo_figures(name):
    frame = check(figure_scene(name))
    assert frame.covered.sum() > 10_000


@needs_armadillo
def test_armadillo_soup():
    check(figure_scene("fig3-lit-three-quarter", "soup", width=320, height=180))


@needs_armadillo
@pytest.mark.parametrize("mode", ["indexed", "soup"])
def test_roll_subset(mode):
    """Figure 4 at full size, 8 of its 400 draws (front row, back row, the middle, a corner)."""
    scene = figure_scene("fig4-roll", mode)
    scene = scene.replace(draws=[scene.draws[i] for i in (0, 9, 19, 190, 210, 380, 390, 399)])
    frame = check(scene)
    assert len(np.unique(frame.draw_index())) == 9  # every draw wins pixels (and the clear colour)


@needs_armadillo
def test_roll_small_frame():
    """40 of the Armadillos into 96 x 54 pixels: every triangle is tiny, most hold no centre."""
    scene = figure_scene("fig4-roll", width=96, height=54)
    check(scene.replace(draws=scene.draws[3::10]))


# ---- scenes made to exercise every path ---------------------------------------------------

coord = st.floats(-3.0, 3.0, allow_nan=False, width=32)


@st.composite
def meshes(draw, max_triangles=6):
    """Soup or indexed, with (rarely) huge or non-finite coordinates, a shared pool of vertices."""
    n_tri = draw(st.integers(1, max_triangles))
    n_vert = 3 * n_tri
    pos = np.array([[draw(coord) for _ in range(3)] for _ in range(n_vert)], F32)
    if draw(st.integers(0, 7)) == 0:  # far beyond the guard band, or not finite
        i = draw(st.integers(0, n_vert - 1))
        pos[i, draw(st.integers(0, 2))] = draw(st.sampled_from([3e4, -3e4, 1e30, np.inf, np.nan]))
    col = np.array([[draw(st.floats(0.0, 1.5, width=32)) for _ in range(3)] for _ in range(n_vert)], F32)
    nrm = np.array([[draw(st.floats(-1.0, 1.0, width=32)) for _ in range(3)] for _ in range(n_vert)], F32)
    if draw(st.integers(0, 5)) == 0:
        nrm[0] = (0.0, -0.0, 0.0)  # normalize(0) is NaN: the output stage clamps it to 0
    mesh = SimpleMeshData(pos, col, nrm)
    if draw(st.booleans()):
        mesh = to_indexed(mesh)
        if draw(st.booleans()):  # reuse vertices across triangles, in any order
            idx = np.array([draw(st.integers(0, mesh.vertex_count - 1)) for _ in range(3 * n_tri)], np.uint32)
            mesh = SimpleMeshData(mesh.positions, mesh.colors, mesh.normals, idx)
    return mesh


@st.composite
def scenes(draw):
    width, height = draw(st.sampled_from([(16, 16), (23, 17), (40, 24), (7, 31)]))
    n = draw(st.integers(1, 4))
    draws = []
    for _ in range(n):
        if draws and draw(st.integers(0, 3)) == 0:  # the same draw again: equal depths everywhere
            draws.append(draws[-1] if draw(st.booleans()) else Draw(draws[-1].mesh, draws[-1].model2world,
                                                                        draw(st.sampled_from(["lit", "normals"]))))
            continue
        m = vmlib.make_translation([draw(st.floats(-1.0, 1.0)) for _ in range(3)]) @ vmlib.make_rotation_y(
            draw(st.floats(-math.pi, math.pi))) @ vmlib.make_scaling(*(draw(st.sampled_from([1.0, -1.0, 0.5, 2.0]))
                                                                       for _ in range(3)))
        draws.append(Draw(draw(meshes()), m, draw(st.sampled_from(["lit", "normals"]))))
    # radius below the meshes' extent puts the camera among them: triangles cross the near plane
    camera = OrbitCamera(draw(st.floats(-math.pi, math.pi)), draw(st.floats(-1.5, 1.5)),
                         draw(st.sampled_from([0.05, 0.5, 1.5, 4.0, 10.0, 60.0])))
    projection = None
    if draw(st.integers(0, 3)) == 0:  # a wide or narrow field of view, near and far planes close
        projection = vmlib.make_perspective_projection(draw(st.floats(0.2, 2.8)), width / height,
                                                       draw(st.sampled_from([0.01, 0.1, 1.0])),
                                                       draw(st.sampled_from([2.0, 5.0, 100.0])))
    light = DirectionalLight(direction=[draw(st.floats(-1.0, 1.0)) for _ in range(2)] + [0.5],
                             diffuse=[draw(st.floats(0.0, 1.0)) for _ in range(3)],
                             ambient=[draw(st.sampled_from([0.0, -0.0, 0.05, 0.3])) for _ in range(3)])
    return Scene(draws, width=width, height=height, camera=camera, projection=projection, light=light,
                 clear_color=[draw(st.floats(-0.5, 1.5)) for _ in range(3)], depth_test=draw(st.booleans()),
                 cull_back_faces=draw(st.booleans()), srgb=draw(st.booleans()))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_random_scenes(scene):
    check(scene)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1), st.booleans(), st.booleans())
def test_many_triangles_through_the_near_plane(seed, cull, depth_test):
    """Hundreds of overlapping triangles around a camera inside them: many are clipped."""
    rng = np.random.default_rng(seed)
    n = 300
    pos = rng.uniform(-2.0, 2.0, (3 * n, 3)).astype(F32)
    mesh = SimpleMeshData(pos, rng.uniform(0, 1, (3 * n, 3)).astype(F32), rng.normal(size=(3 * n, 3)).astype(F32))
    scene = Scene([Draw(mesh), Draw(to_indexed(mesh), vmlib.make_rotation_y(0.3), "normals")], width=48, height=32,
                  camera=OrbitCamera(0.3, 0.2, 0.05), cull_back_faces=cull, depth_test=depth_test)
    check(scene)


def _counting_clip(monkeypatch):
    from softraster.backends import numba_backend

    calls = []
    real = numba_backend._clip_crossing

    def counting(*args):
        out = real(*args)
        calls.append(out[0].shape[0])  # pieces kept
        return out

    monkeypatch.setattr(numba_backend, "_clip_crossing", counting)
    return calls


@pytest.mark.parametrize("cull", [True, False])
def test_clipped_triangles_win_pixels(monkeypatch, cull):
    """Triangles through the near plane and beyond the guard band: their pieces cover pixels."""
    calls = _counting_clip(monkeypatch)
    pos = np.array([[-2, -2, -0.05], [2, -2, -0.05], [0, 2, -3.0],  # through the near plane (n = 0.1)
                    [-1, -1, -2.0], [1e5, -0.5, -2.0], [-1, 1, -2.0],  # far beyond the guard band in x
                    [0.5, -0.2, 0.5], [0.6, 0.2, -1.5], [-0.4, 0.3, -0.8]], F32)  # behind the camera and in front
    pos = np.concatenate([pos, pos[:, [0, 2, 1]] * F32([1, 1, 1])])
    n = pos.shape[0]
    mesh = SimpleMeshData(pos, np.full((n, 3), 0.7, F32), np.tile(F32([0, 0, 1]), (n, 1)))
    scene = Scene([Draw(mesh), Draw(to_indexed(mesh), shading="normals")], width=40, height=30,
                  camera=np.eye(4, dtype=F32), cull_back_faces=cull)
    frame = check(scene)
    assert calls and sum(calls) > 0
    assert frame.covered.sum() > 100


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_exact_ties_on_shared_edges(data):
    """Edge pairs and fans with corners on pixel centres or half pixels, placed exactly in window
    space: centres lie on shared edges (horizontal ones too) and the tie rule decides them."""
    from softraster.testing import flat_scene, fixed_to_ndc
    from softraster.testing import strategies as sst

    width, height = data.draw(st.sampled_from([(16, 16), (17, 11), (24, 13)]))
    if data.draw(st.booleans()):
        tris = data.draw(sst.edge_pairs(width, height)).reshape(-1, 2)
    else:
        centre, ring = data.draw(sst.fans(width, height))
        n = ring.shape[0]
        tris = np.concatenate([[centre, ring[i], ring[(i + 1) % n]] for i in range(n)])
    ndc = fixed_to_ndc(tris[:, 0], tris[:, 1], width, height)
    z = np.full((ndc.shape[0], 1), data.draw(st.sampled_from([0.0, 0.3])), F32)
    pos = np.concatenate([ndc, z], axis=1)
    if data.draw(st.booleans()):
        pos = pos.reshape(-1, 3, 3)[:, [0, 2, 1]].reshape(-1, 3)  # the other winding
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    mesh = SimpleMeshData(pos, rng.uniform(0, 1, (pos.shape[0], 3)).astype(F32), np.tile(F32([0, 0, 1]), (pos.shape[0], 1)))
    check(flat_scene([mesh], width, height, cull_back_faces=False, depth_test=data.draw(st.booleans())))


def test_vertex_stage_is_the_references_on_extreme_positions():
    """The vertex stage's words (snapped position, or NOT_OK; pixel-centre key) against the
    reference's clip.outcodes, setup.to_window and setup.centre_range, vertex by vertex, on
    positions up to float32's limits, infinite and NaN: where w is finite but g w overflows,
    where x or y alone is not finite, on the guard band's edges."""
    from softraster.backends import numba_backend, numba_kernels as K
    from softraster.pipeline import setup, vertex

    rng = np.random.default_rng(11)
    n, width, height = 20_000, 97, 61
    scale = rng.choice(np.array([0.5, 3.0, 3e2, 3e4, 1e30, 1e37, 3e38, np.inf, np.nan], F32), (n, 3))
    with np.errstate(over="ignore"):
        pos = (rng.normal(size=(n, 3)) * scale).astype(F32)
    view = numba_backend._View(width, height)
    scene = figure_scene("fig2-default", width=width, height=height)
    for m in [scene.uniforms(scene.draws[0])[0],
              np.diag(F32([1, 1, 1e-3, 1])),  # (the guard band at |x| about 339: scale 3e2 straddles it)
              np.diag(F32([1, 1, 1, 1e37]))]:  # (w finite, g w infinite)
        m = np.asarray(m, F32)
        xy, key = np.empty(n, np.int64), np.empty(n, np.uint32)
        K._vertex_range(*[np.ascontiguousarray(pos[:, i]) for i in range(3)], m, view.view, width, height, xy, key)
        with np.errstate(all="ignore"):
            pos_clip = vertex.transform_positions(pos, m)
            win = setup.to_window(pos_clip, width, height, clip.GUARD_BAND_PX)
            ok = (clip.outcodes(pos_clip, view.planes) == 0) & win.valid
            x_fix, y_fix = np.where(ok, win.x_fix, 0), np.where(ok, win.y_fix, 0)
        first_x, last_x = setup.centre_range(x_fix, x_fix, width)
        first_y, last_y = setup.centre_range(y_fix, y_fix, height)
        kx = np.minimum(first_x, width) + np.maximum(last_x, -1) + 1
        ky = np.minimum(first_y, height) + np.maximum(last_y, -1) + 1
        assert 0 < ok.sum() < n
        np.testing.assert_array_equal(xy, np.where(ok, (y_fix << 32) | (x_fix & 0xFFFFFFFF), K.NOT_OK))
        np.testing.assert_array_equal(key, np.where(ok, kx | (ky << 16), K.KEY_ALWAYS).astype(np.uint32))


@pytest.mark.parametrize("cull", [True, False])
def test_triangles_smaller_than_a_pixel_around_its_centre(cull):
    """Triangles of about a pixel, each around a centre (corners on the centre, on its row or
    column, on the next ones, or anywhere near): those whose box holds up to four centres are
    dropped in setup where they miss them all (the rasterizer's test, its tie rule included),
    kept where they cover one; larger boxes are kept. Both windings, several draws of one
    mesh: the same bits."""
    from softraster.testing import fixed_to_ndc, flat_scene

    rng = np.random.default_rng(5)
    width, height, n = 24, 16, 3000
    centre = np.stack([rng.integers(0, width, n) * 256 + 128, rng.integers(0, height, n) * 256 + 128], axis=1)
    corners = centre[:, None, :] + rng.choice([-300, -160, -128, -64, -1, 0, 1, 64, 128, 160, 384], (n, 3, 2))
    on_centre = rng.random(n) < 0.2
    corners[on_centre, 0] = centre[on_centre]
    xy = corners.reshape(-1, 2)
    ndc = fixed_to_ndc(xy[:, 0], xy[:, 1], width, height)
    pos = np.concatenate([ndc, rng.uniform(-0.5, 0.5, (ndc.shape[0], 1)).astype(F32)], axis=1)
    mesh = SimpleMeshData(pos, rng.uniform(0, 1, pos.shape).astype(F32), np.tile(F32([0, 0, 1]), (pos.shape[0], 1)))
    scene = flat_scene([mesh, to_indexed(mesh), mesh], width, height, cull_back_faces=cull)
    frame = check(scene)
    assert 0 < frame.covered.sum() < width * height


def test_the_kernels_refuse_frames_beyond_their_integer_widths():
    """The vertex stage's int32 positions and 16-bit key fields hold for the sides a Scene
    accepts (``scene.MAX_SIDE``); a larger frame is refused by name, not drawn wrongly."""
    from softraster.backends import numba_backend, numba_kernels as K
    from softraster.scene import MAX_SIDE

    numba_backend._View(MAX_SIDE, MAX_SIDE)
    numba_backend._View(K.MAX_KEY_SIDE, 1)
    with pytest.raises(ValueError, match="too large for the kernels"):
        numba_backend._View(K.MAX_KEY_SIDE + 1, 1)


def test_edge_rule_is_the_references():
    """The kernels' edge function and tie rule against ``setup.edge_coefficients``."""
    from softraster.backends import numba_kernels as K
    from softraster.pipeline import setup

    rng = np.random.default_rng(7)
    x = rng.integers(-3, 4, (500, 3)) * 128
    y = rng.integers(-3, 4, (500, 3)) * 128
    t = setup.Triangles(np.zeros((500, 3), np.int64), np.zeros(500, np.int64), x, y, np.ones(500, np.int64),
                        np.zeros((500, 4), np.int64))
    a, b, c, owns = setup.edge_coefficients(t)
    for k in range(500):
        for i in range(3):
            j, m = (i + 1) % 3, (i + 2) % 3
            assert K._edge(x[k, j], y[k, j], x[k, m], y[k, m]) == (a[k, i], b[k, i], c[k, i], int(owns[k, i]) - 1)


def test_hypothesis_strategies_scenes():
    """The project's own scene strategy (softraster.testing.strategies.scenes)."""
    from softraster.testing import strategies as sst

    @settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(sst.scenes())
    def inner(scene):
        check(scene)

    inner()


def test_edge_cases_of_the_frame():
    mesh = figure_scene("fig2-default").draws[0].mesh
    check(Scene([], width=5, height=3))  # nothing drawn
    check(Scene([Draw(mesh)], width=1, height=1))
    check(Scene([Draw(mesh)], width=300, height=1, camera=OrbitCamera(0.2, 0.1, 3.0)))
    empty = SimpleMeshData(np.zeros((0, 3), F32), np.zeros((0, 3), F32), np.zeros((0, 3), F32))
    check(Scene([Draw(empty), Draw(mesh)], width=32, height=32))


# ---- pieces of the design -------------------------------------------------------------------


@pytest.mark.parametrize("threads", [2, 3])
def test_any_number_of_threads_gives_the_same_frame(monkeypatch, threads):
    """Every stage split over threads (bands of rows, ranges of vertices and triangles), even
    on a small frame: the same bits as the reference."""
    from softraster.backends import numba_backend

    monkeypatch.setattr(numba_backend, "thread_count", lambda: threads)
    monkeypatch.setattr(numba_backend, "SMALL_WORK", 0)
    monkeypatch.setattr(numba_backend, "SMALL_RASTER", 0)
    mesh = figure_scene("fig2-default").draws[0].mesh
    check(Scene([Draw(mesh), Draw(mesh, vmlib.make_translation((0.5, 0.2, 8.0)), shading="normals")], width=97,
                height=61, camera=OrbitCamera(0.3, 0.2, 10.0)))  # (the near plane cuts the second draw)


@pytest.mark.parametrize("threads", [2, 3])
@pytest.mark.parametrize("per_batch", [3, 16])
@pytest.mark.parametrize("small_raster", [0, 1 << 30])
def test_batches_on_threads_give_the_same_frame(monkeypatch, threads, per_batch, small_raster):
    """Batches of draws of one mesh on several threads: a work item per two draws (their vertex
    stage and setup at once) where a batch has enough draws, else ranges of each draw; each batch
    rasterized on all threads, or on one while the next batch is set up. Draws that tie in
    depth, cross the near plane, and lie outside the frustum: the same bits."""
    from softraster.backends import numba_backend

    mesh = figure_scene("fig2-default").draws[0].mesh
    monkeypatch.setattr(numba_backend, "thread_count", lambda: threads)
    monkeypatch.setattr(numba_backend, "SMALL_WORK", 0)
    monkeypatch.setattr(numba_backend, "SMALL_RASTER", small_raster)
    monkeypatch.setattr(numba_backend, "BATCH_VERTICES", per_batch * max(mesh.vertex_count, mesh.triangle_count))
    small = vmlib.make_scaling(0.3, 0.3, 0.3)
    models = [vmlib.make_translation((0.6 * (k % 8) - 2.1, 1.0 * (k // 8) - 2.0, -0.2 * k)) @ small for k in range(40)]
    models[1] = models[0]  # a tie in depth
    models[3] = vmlib.make_translation((40.0, 0.0, 0.0))  # outside the frustum
    models[21] = vmlib.make_translation((0.5, 0.2, 8.0))  # through the near plane
    draws = [Draw(mesh, m, shading=("lit", "normals")[k % 2]) for k, m in enumerate(models)]
    frame = check(Scene(draws, width=97, height=61, camera=OrbitCamera(0.3, 0.2, 10.0)))
    assert len(np.unique(frame.draw_index())) == 39  # (the clear colour, every draw but the one tied behind draw 0 and the one outside)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("srgb", [False, True])
def test_pixels_won_again_by_later_batches_keep_the_last_code(monkeypatch, threads, srgb):
    """Batches of one draw each (two meshes taking turns) that win the same pixels again, with
    the depth test off (every later fragment wins) and on: each pixel's colour code is encoded
    where it is shaded, so a pixel shaded by several batches keeps the last one's, in linear
    and in sRGB; the clear colour image filled beside the first batch's set-up."""
    from softraster.backends import numba_backend

    monkeypatch.setattr(numba_backend, "thread_count", lambda: threads)
    monkeypatch.setattr(numba_backend, "SMALL_WORK", 0)
    cylinder = figure_scene("fig2-default").draws[0].mesh
    soup = to_soup(cylinder)
    draws = [Draw((cylinder, soup)[k % 2], vmlib.make_translation((1.1 * k - 2.8, 0.3 * k - 4.0, 0.5 * (-1) ** k)),
                  shading=("lit", "normals")[k % 3 == 1]) for k in range(6)]  # (overlapping, nearer and farther in turn)
    for depth_test in (False, True):
        frame = check(Scene(draws, width=64, height=40, camera=OrbitCamera(0.3, 0.2, 20.0), depth_test=depth_test,
                            srgb=srgb, clear_color=(0.25, 0.5, 0.125)))
        assert len(np.unique(frame.draw_index())) == 7  # (every draw wins pixels, and the clear colour stays)


def test_in_threads_does_every_range_once_and_alongside_once():
    """The backend's thread pool: every item in exactly one range, ``alongside`` called once
    (on whatever thread), for any number of threads, items and ranges; what a thread raises
    is raised."""
    from softraster.backends import numba_backend

    def record(lo, hi, out):
        out.extend(range(lo, hi))

    for threads in (1, 2, 3):
        for n_items in (0, 1, 5, 40):
            for with_side, blocks in ((False, None), (True, None), (True, 1), (False, 7), (True, 100)):
                done, side = [], []
                numba_backend._in_threads(threads, n_items, record, done, blocks=blocks,
                                          alongside=(lambda: side.append(1)) if with_side else None)
                assert sorted(done) == list(range(n_items)) and len(side) == with_side

    def fail():
        raise ArithmeticError("alongside")

    for threads in (1, 2):
        with pytest.raises(ArithmeticError, match="alongside"):
            numba_backend._in_threads(threads, 10, record, [], alongside=fail)

    def fail_first(lo, hi, out):
        if lo == 0:
            raise ArithmeticError("range")
        record(lo, hi, out)

    for threads in (2, 3):  # a range that raises, on whatever thread: raised once the others are done
        done = []
        with pytest.raises(ArithmeticError, match="range"):
            numba_backend._in_threads(threads, 40, fail_first, done)
        assert len(done) == len(set(done)) and set(done) <= set(range(1, 40))


def test_numbas_thread_count_limits_the_backends_threads():
    """``numba.set_num_threads`` (what a batch worker sets) is the backend's thread count too."""
    import numba

    from softraster.backends import numba_backend

    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        assert numba_backend.thread_count() == 1
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        assert numba_backend.thread_count() == numba.config.NUMBA_NUM_THREADS
    finally:
        numba.set_num_threads(before)


def test_the_first_render_says_when_it_compiles(monkeypatch, capsys):
    """A kernel the disk cache lacks is announced on stderr before its first call, once; a
    cached or already loaded one is not."""
    from types import SimpleNamespace

    from softraster.backends import numba_backend, numba_kernels as K

    numba_render(Scene([Draw(figure_scene("fig2-default").draws[0].mesh)], width=8, height=6))
    assert all(numba_backend._cached(k) is True for k in K.KERNELS)  # (Numba's cache index read as Numba does)

    class Kernel:  # what _say_if_compiling reads of a dispatcher
        def __init__(self, name, signatures):
            self.__name__, self.signatures, self._cache = name, signatures, SimpleNamespace(_cache_path="/c")

    def fake(name, signatures=()):
        return Kernel(name, list(signatures))

    cold, warm, loaded = fake("cold"), fake("warm"), fake("loaded", ["sig"])
    monkeypatch.setattr(numba_backend, "_cached", lambda k: k is warm)
    monkeypatch.setattr(numba_backend, "_CHECKED", set())
    numba_backend._say_if_compiling([warm, loaded])
    assert capsys.readouterr().err == ""
    numba_backend._say_if_compiling([cold, warm, loaded])
    numba_backend._say_if_compiling([cold])
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "compiling the Numba backend's kernels (cold), once" in err
    assert "later runs load them from the cache in /c" in err


def test_frames_of_one_size_share_no_pixels():
    """The per-pixel buffers kept between renders of one size start each frame cleared:
    a frame that covers less, or draws without the depth test, after one that covered more;
    and a frame's arrays made when first read are its own, after later renders."""
    mesh = figure_scene("fig2-default").draws[0].mesh
    near, far = OrbitCamera(0.3, 0.2, 6.0), OrbitCamera(-0.4, 0.5, 40.0)
    scenes = [Scene([Draw(mesh)], width=48, height=40, camera=near),
              Scene([Draw(mesh, shading="normals")], width=48, height=40, camera=far),
              Scene([Draw(mesh)], width=48, height=40, camera=near, depth_test=False, clear_color=(0.9, 0.1, 0.4)),
              Scene([], width=48, height=40)]
    frames = [numba_render(s) for s in scenes]  # nothing read before the last render
    for scene, frame in zip(scenes, frames):
        assert_same_frame(render_numpy(scene), frame)


def test_a_kept_frame_holds_none_of_the_per_pixel_buffers():
    """A frame the caller keeps (its arrays not yet made) holds its own colour image and the
    copies of its written pixels, not the per-pixel buffers of the pool (some 36 bytes a
    pixel): once the pool lets them go, they are freed."""
    import gc
    import weakref

    from softraster.backends import numba_backend

    scene = Scene([Draw(figure_scene("fig2-default").draws[0].mesh)], width=48, height=40,
                  camera=OrbitCamera(0.3, 0.2, 6.0))
    frame = numba_render(scene)
    kept = [weakref.ref(pixels) for pixels in numba_backend._POOL]
    numba_backend._POOL.clear()
    gc.collect()
    assert kept and all(ref() is None for ref in kept)
    assert_same_frame(render_numpy(scene), frame)


def test_scratch_kept_between_renders_forgets_the_meshes():
    """The per-vertex buffers kept between renders (a mesh's coordinates among them) hold
    nothing of the last render: a mesh changed in place, or another mesh of as many vertices
    (a soup and its indexed twin), renders as the reference does."""
    soup = to_soup(figure_scene("fig2-default").draws[0].mesh)
    positions = soup.positions.copy()
    mesh = SimpleMeshData(positions.copy(), soup.colors, soup.normals)  # (its own arrays, to change)
    scene = Scene([Draw(mesh)], width=48, height=40, camera=OrbitCamera(0.3, 0.2, 6.0))
    assert_same_frame(render_numpy(scene), numba_render(scene))
    mesh.positions[:] = positions[::-1]  # the same vertex count, other triangles
    assert_same_frame(render_numpy(scene), numba_render(scene))
    other = SimpleMeshData(positions * F32(0.5), soup.colors, soup.normals)
    both = scene.replace(draws=[Draw(other), Draw(mesh, shading="normals"), Draw(to_indexed(other))])
    assert_same_frame(render_numpy(both), numba_render(both))



@pytest.mark.parametrize("tested", [0, 1 << 12])
def test_draws_outside_the_frustum_are_skipped_without_changing_pixels(monkeypatch, tested):
    """A mesh behind the camera or beyond the far plane is skipped; a mesh that merely touches
    a plane is not. The backend's frame is the reference's whether it tests the draws'
    boxes or, for a small mesh, draws them (``BOUNDS_TESTED``)."""
    from softraster.backends import numba_backend

    monkeypatch.setattr(numba_backend, "BOUNDS_TESTED", tested)
    mesh = figure_scene("fig2-default").draws[0].mesh
    planes = clip.clip_planes(64, 48)
    scene = Scene([Draw(mesh)], width=64, height=48)
    lo, hi = mesh.positions.min(axis=0), mesh.positions.max(axis=0)
    behind = scene.uniforms(Draw(mesh, vmlib.make_translation((0.0, 0.0, 20.0))))[0]
    beyond = scene.uniforms(Draw(mesh, vmlib.make_translation((0.0, 0.0, -200.0))))[0]
    visible = scene.uniforms(Draw(mesh))[0]
    assert clip.bounds_outside_frustum(lo, hi, behind, planes)
    assert clip.bounds_outside_frustum(lo, hi, beyond, planes)
    assert not clip.bounds_outside_frustum(lo, hi, visible, planes)
    assert not clip.bounds_outside_frustum(lo * np.inf, hi, visible, planes)
    scene = Scene([Draw(mesh, vmlib.make_translation((0.0, 0.0, 20.0))), Draw(mesh)], width=64, height=48)
    check(scene)


def test_a_skipped_draw_would_have_drawn_nothing():
    """Sweep a mesh across the near, far and side planes: whenever the bounds test skips the
    draw, the reference pipeline run without the skip keeps no triangle at all (not even a
    clipped piece), and close to each plane the skip stops before the mesh enters."""
    from softraster.pipeline import render as R

    mesh = figure_scene("fig2-default").draws[0].mesh
    lo, hi = mesh.positions.min(axis=0), mesh.positions.max(axis=0)
    planes = clip.clip_planes(32, 24)
    skipped = drawn = 0
    for axis, values in ((2, np.linspace(-106.0, -85.0, 120)), (2, np.linspace(5.0, 15.0, 120)),
                         (0, np.linspace(-2000.0, -400.0, 60)), (1, np.linspace(400.0, 3000.0, 60))):
        for v in values:
            t = [0.0, 0.0, -10.0]
            t[axis] = float(v)
            scene = Scene([Draw(mesh, vmlib.make_translation(t))], width=32, height=24)
            pcw = scene.uniforms(scene.draws[0])[0]
            if clip.bounds_outside_frustum(lo, hi, pcw, planes):
                skipped += 1
                assert R.draw_geometry(scene, scene.draws[0], 0).tri.shape[0] == 0, t
            else:
                drawn += 1
    assert skipped > 100 and drawn > 100


def test_bounds_test_on_a_stack_of_matrices_is_the_per_draw_test():
    mesh = figure_scene("fig2-default").draws[0].mesh
    lo, hi = mesh.positions.min(axis=0), mesh.positions.max(axis=0)
    scene = Scene([Draw(mesh)], width=64, height=48)
    mats = np.array([scene.uniforms(Draw(mesh, vmlib.make_translation((x, 0.0, z))))[0]
                     for z in np.linspace(-200.0, 30.0, 60) for x in (0.0, 9000.0)])
    planes = clip.clip_planes(64, 48)
    stacked = clip.bounds_outside_frustum(lo, hi, mats, planes)
    assert stacked.dtype == bool and stacked.shape == (120,) and 0 < stacked.sum() < 120
    assert stacked.tolist() == [clip.bounds_outside_frustum(lo, hi, m, planes) for m in mats]


def test_stage_timer_reports_every_stage():
    scene = figure_scene("fig2-top", width=64, height=48)
    for render in (render_numpy, numba_render):
        timer = StageTimer()
        render(scene, timer=timer)
        assert set(timer.seconds) == set(STAGES)
        assert all(t >= 0 for t in timer.seconds.values()) and sum(timer.seconds.values()) > 0


def test_progress_is_called_per_draw():
    mesh = figure_scene("fig2-default").draws[0].mesh
    calls = []
    numba_render(Scene([Draw(mesh), Draw(mesh)], width=8, height=8), progress=lambda i, n: calls.append((i, n)))
    assert calls == [(1, 2), (2, 2)]


def test_position_columns_and_bounds_are_the_references():
    """``K.position_columns``: the columns bit for bit, the box as ``render.mesh_bounds`` (NaN
    in a column makes its bounds NaN; a zero's sign aside) on special values."""
    from softraster.backends import numba_kernels as K
    from softraster.pipeline import vertex
    from softraster.pipeline.render import mesh_bounds

    rng = np.random.default_rng(5)
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1e-45, -3e38], F32)
    for n in (3, 6, 999):
        pos = rng.normal(size=(n, 3)).astype(F32)
        if n > 3:
            pos.reshape(-1)[rng.integers(0, pos.size, n // 2 + 1)] = rng.choice(special, n // 2 + 1)
        mesh = SimpleMeshData(pos, np.zeros_like(pos), np.zeros_like(pos))
        columns, lo, hi = np.empty((3, n), F32), np.empty(3, F32), np.empty(3, F32)
        K.position_columns(mesh.positions, columns, lo, hi)
        np.testing.assert_array_equal(columns.view(np.uint32), vertex.position_columns(pos).view(np.uint32))
        ref_lo, ref_hi = mesh_bounds(mesh)
        np.testing.assert_array_equal(lo, ref_lo)  # (NaN equals NaN here, and 0 equals -0)
        np.testing.assert_array_equal(hi, ref_hi)


def test_scalar_helpers_follow_numpy_on_special_values():
    from softraster.backends import numba_kernels as K
    from softraster.pipeline import output

    special = np.array([-0.0, 0.0, np.nan, -np.nan, np.inf, -np.inf, 1e-45, -1e-45, 0.5, 1.0, 2.0, -1.0,
                        np.nextafter(F32(1), F32(2))], F32)
    clamped = output.clamp01(special)
    assert np.array_equal(np.array([K.clamp01(v) for v in special], F32).view(np.uint32), clamped.view(np.uint32))
    maxed = np.maximum(F32(0.0), special)
    ours = np.array([K.np_maximum(F32(0.0), v) for v in special], F32)
    assert np.array_equal(np.isnan(ours), np.isnan(maxed))
    ok = ~np.isnan(maxed)
    assert np.array_equal(ours[ok].view(np.uint32), maxed[ok].view(np.uint32))


def test_encode_matches_the_reference_around_every_threshold():
    """The shader's encoder (the output stage's twin) on every float32 within 3 ulps of each
    sRGB threshold, and on the first and last float32 of every bucket of its lookup."""
    from softraster.backends import numba_kernels as K
    from softraster.pipeline import output

    t32 = output.SRGB_THRESHOLDS.astype(F32)
    near = [t32]
    for _ in range(3):
        near.append(np.nextafter(near[-1], F32(2)))
    lower = [t32]
    for _ in range(3):
        lower.append(np.nextafter(lower[-1], F32(-1)))
    bucket_ends = (np.arange(0x3F81, dtype=np.uint32)[:, None] << 16 | np.array([0, 0xFFFF], np.uint32)).view(F32)
    values = np.clip(np.concatenate(near + lower + [np.linspace(0, 1, 4001, dtype=F32), np.array([0.0, -0.0, 1.0], F32),
                                                    bucket_ends.ravel()]), 0, 1).astype(F32)
    first, bounds = output.srgb_buckets(output.SRGB_THRESHOLDS)
    for srgb in (True, False):
        codes = [K.encode_channel(v, b, srgb, first, bounds) for v, b in zip(values, values.view(np.uint32))]
        np.testing.assert_array_equal(np.array(codes, np.uint8), output.encode(values, srgb))


def test_clear_colour_image_of_any_size_is_filled_rows():
    """``fill_color``, group by group of bands of rows, on an image's bytes as words: together
    ``filled_rows`` of the clear colour's code, for any number of groups and of rows, and
    every row length modulo 8 (the words' tail)."""
    from softraster.backends import numba_kernels as K
    from softraster.pipeline.render import filled_rows

    code = np.array([7, 130, 255], np.uint8)
    for width, height in [(w, h) for w in range(1, 10) for h in (1, 7, 8, 9, 17, 40)] + [(1280, 720)]:
        for n_groups in (1, 2, 3):
            words = np.zeros(-(-3 * width * height // 8), np.uint64)
            for g in range(n_groups):  # (one group at a time, as the threads do)
                K.fill_color(g, g + 1, n_groups, words, *np.tile(code, 8).view(np.uint64), width, height, 3)
            np.testing.assert_array_equal(words.view(np.uint8)[:3 * width * height].reshape(-1, 3),
                                          filled_rows(code, width * height))


def test_output_copies_the_listed_pixels():
    """``finish_pixels``: the listed pixels, their linear colour (bit patterns: -0.0 stays
    -0.0) and key, in list order; their stamps set back to -1, no other."""
    from softraster.backends import numba_kernels as K

    n = 50
    rng = np.random.default_rng(2)
    linear = rng.uniform(-1, 1, (n, 3)).astype(F32)
    linear[3, 1] = -0.0
    key = rng.integers(0, 1 << 60, n, dtype=np.uint64)
    listed = rng.permutation(n).astype(np.int32)[:13]
    listed[0] = 3
    stamp = np.full(n, 7, np.int32)
    touched, linear_out, key_out = np.empty(13, np.int32), np.empty((13, 3), F32), np.empty(13, np.uint64)
    K.finish_pixels(listed, linear, key, stamp, touched, linear_out, key_out)
    np.testing.assert_array_equal(touched, listed)
    assert np.array_equal(linear_out.view(np.uint32), linear[listed].view(np.uint32))
    np.testing.assert_array_equal(key_out, key[listed])
    assert (stamp[listed] == -1).all() and np.count_nonzero(stamp == 7) == n - 13


def test_importing_softraster_does_not_import_numba():
    code = "import sys, softraster; softraster.render; assert 'numba' not in sys.modules, 'numba imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_bench_command_prints_a_table(capsys):
    from softraster.cli import main

    assert main(["bench", "fig2-default", "--width", "32", "--height", "24", "--backends", "numpy,numba",
                 "--modes", "soup,indexed", "--repeat", "1"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| fig2-default")]
    assert len(rows) == 4 and all(len(r.split("|")) == 14 for r in rows)
    assert re.search(r"- fig2-default numba: (indexed is [\d.]+x faster than soup|soup is [\d.]+x faster than indexed)",
                     out)
    assert "slower" not in out and "CPU:" in out


def test_row_spans_are_the_centres_the_edge_tests_cover():
    """``_span`` (a wide box's covered columns of a row, by float64 division) against testing
    every column ``e + k step >= 0`` of the box, on random, tie and boundary cases, small and
    as large as the guard band lets edge functions grow (``|e|`` up to ``2**50``, where a
    rounded quotient of two integers comes closest to an integer it is not)."""
    from softraster.backends import numba_kernels as K

    rng = np.random.default_rng(11)
    for i in range(8000):
        if i % 2:
            step = int(rng.choice([0, 1, -1, 256, -256, int(rng.integers(-5000, 5000))]))
            m = int(rng.integers(-40, 40))
        else:  # large: a crossing m columns away, the edge function there within a step of 0
            step = int(rng.choice([-1, 1])) * int(rng.integers(1, 1 << 26))
            m = int(rng.integers(-(1 << 24), 1 << 24))
        delta = int(rng.choice([int(rng.integers(-2, 3)), int(rng.integers(-abs(step), abs(step) + 1))]))
        e = -m * step + delta
        x0 = int(rng.integers(-3, 50))
        lo = x0 + max(0, m + int(rng.integers(-3, 4)))
        hi = lo + int(rng.integers(-1, 40))
        cols = [x for x in range(lo, hi + 1) if e + (x - x0) * step >= 0]
        got_lo, got_hi = K._span.py_func(np.int64(e), np.int64(step), x0, lo, hi)
        assert list(range(got_lo, got_hi + 1)) == cols, (e, step, x0, lo, hi)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("depth_test", [True, False])
def test_strips_of_thin_triangles_taller_than_many_bands(monkeypatch, threads, depth_test):
    """A strip of triangles many bands of rows tall, more of them side by side than the
    rasterizer takes at once (``RASTER_CHUNK``: it goes band by band through those), each
    drawn twice in a row at one depth (the tie: the first stays with the depth test on, the
    last wins with it off) and crossed by a strip that leans in depth; boxes narrow (each
    centre tested) and wide (row spans, starting and ending at odd columns), corners on pixel
    centres (edges through centres: the tie rule decides them), half pixels and odd sub-pixel
    steps, both windings, on one thread and on two (bands dealt to them): the reference's
    frame."""
    from softraster.backends import numba_backend
    from softraster.backends import numba_kernels as K
    from softraster.testing import fixed_to_ndc, flat_scene

    monkeypatch.setattr(numba_backend, "thread_count", lambda: threads)
    monkeypatch.setattr(numba_backend, "SMALL_RASTER", 0)
    width, height = 192, 70
    rng = np.random.default_rng(3)
    n_quads = 64
    steps = rng.choice([1, 1, 1, 2, 3, 5, 9], n_quads) * 256 + rng.choice([0, 0, 0, 128, 77, -3], n_quads)
    x = -2 * 256 + 128 + np.concatenate([[0], np.cumsum(steps)])  # fixed point, from past the left edge
    top = rng.integers(-2, 12, n_quads + 1) * 256 + rng.choice([128, 128, 0, 5], n_quads + 1)
    bottom = rng.integers(40, 80, n_quads + 1) * 256 + 128
    corners = []
    for k in range(n_quads):  # quad k: two triangles sharing a diagonal
        a, b, c, d = (x[k], top[k]), (x[k + 1], top[k + 1]), (x[k + 1], bottom[k + 1]), (x[k], bottom[k])
        corners += [a, b, c, a, c, d] if k % 2 else [a, c, b, a, d, c]
    xy = np.array(corners, np.float64)
    ndc = fixed_to_ndc(xy[:, 0], xy[:, 1], width, height)
    n = ndc.shape[0]
    flat = np.concatenate([ndc, np.full((n, 1), 0.25, F32)], axis=1)
    lean = np.concatenate([ndc[:, ::-1] * F32(0.9), ndc[:, :1] * F32(0.7)], axis=1)  # rows become columns
    tied = np.stack([flat.reshape(-1, 3, 3)] * 2, axis=1).reshape(-1, 3)  # each triangle, then its copy
    pos = np.concatenate([tied, lean]).astype(F32)
    mesh = SimpleMeshData(pos, rng.uniform(0, 1, (3 * n, 3)).astype(F32), np.tile(F32([0, 0, 1]), (3 * n, 1)))
    for draw in (mesh, to_indexed(mesh)):
        frame = check(flat_scene([draw], width, height, cull_back_faces=False, depth_test=depth_test))
        # (of the tied copies the first stays with the depth test on, the last wins without)
        tri = frame.triangle_index()
        copies = tri[(tri >= 0) & (tri < 4 * n_quads)]
        assert copies.size and set(copies % 2) == {0 if depth_test else 1} and (tri >= 4 * n_quads).any()
        assert 2 * np.unique(copies).size > K.RASTER_CHUNK  # (each copy seen is two records: more than a chunk)


def test_wide_triangles_with_edges_through_pixel_centres():
    """Large triangles whose corners lie on pixel centres (edges through many centres: the
    tie rule decides), every slope, both facings: the row spans give the reference's frame."""
    rng = np.random.default_rng(5)
    n = 60
    centres = (rng.integers(0, 160, (3 * n, 2)) + 0.5) / (80.0, 45.0) - 1.0  # NDC of pixel centres
    pos = np.concatenate([centres, rng.uniform(-0.5, 0.5, (3 * n, 1))], axis=1)
    mesh = SimpleMeshData(pos.astype(F32), rng.uniform(0, 1, (3 * n, 3)).astype(F32),
                          rng.uniform(-1, 1, (3 * n, 3)).astype(F32))
    ortho = np.diag([1.0, 1.0, -0.5, 1.0]).astype(F32)
    for cull in (False, True):
        check(Scene([Draw(mesh), Draw(to_indexed(mesh), shading="normals")], width=160, height=90,
                    projection=ortho, camera=OrbitCamera(0.0, 0.0, 1.0), cull_back_faces=cull))


def test_shading_blocks_of_both_shaders_in_one_batch():
    """Runs of one triangle's pixels longer than a shading block (``SHADE_BLOCK``), across
    rows, in a batch whose draws (one mesh) alternate the two shaders and overlap, so that the
    pixels each draw wins interleave with the other's: the reference's frame."""
    from softraster.backends import numba_kernels as K

    rng = np.random.default_rng(11)
    n = 12
    pos = np.concatenate([rng.uniform(-1.2, 1.2, (3 * n, 2)), rng.uniform(-0.5, 0.5, (3 * n, 1))], axis=1)
    mesh = SimpleMeshData(pos.astype(F32), rng.uniform(0, 1.2, (3 * n, 3)).astype(F32),
                          rng.uniform(-1, 1, (3 * n, 3)).astype(F32))
    ortho = np.diag([1.0, 1.0, -0.5, 1.0]).astype(F32)
    draws = [Draw(mesh, vmlib.make_translation((0.1 * k, -0.05 * k, 0.02 * k)), shading=("lit", "normals")[k % 2])
             for k in range(4)]
    # (widths 49 and 103: pix * (1 / width) rounds below the row at some rows' first pixels)
    for width, height in ((160, 90), (49, 40), (103, 61)):
        frame = check(Scene(draws, width=width, height=height, projection=ortho, camera=OrbitCamera(0.0, 0.0, 1.0),
                            cull_back_faces=False))
        assert frame.covered.sum() > 4 * K.SHADE_BLOCK and len(np.unique(frame.draw_index())) == 5

def test_uniforms_of_all_draws_are_each_draws_own(monkeypatch):
    """The backend's uniforms of every draw at once (one stack of inverses) are
    ``scene.uniforms`` of each draw, bit for bit, and so are they when the normal matrices
    come from those kept from earlier calls; a singular or non-finite model matrix among
    them raises the error the draw's own ``normal_matrix`` raises."""
    from softraster.backends import numba_backend as nb
    from softraster.errors import SingularMatrixError

    monkeypatch.setattr(nb, "NORMALS_KEPT", 30)  # (kept matrices forgotten now and then)
    mesh = figure_scene("fig2-top", width=16, height=16).draws[0].mesh
    rng = np.random.default_rng(3)
    raised = 0
    for trial in range(60):
        mats = [(rng.normal(size=(4, 4)) * 10.0 ** rng.integers(-4, 5, (4, 4))).astype(F32) for _ in range(12)]
        if trial % 5 == 0:
            mats[int(rng.integers(0, 12))][:, 1] = 0.0  # singular
        draws = [Draw(mesh, m) for m in mats + [mats[4]]]  # (a model matrix twice)
        draws.append(Draw(mesh, normal_matrix_override=np.eye(3, dtype=F32) * 2))
        scene = Scene(draws, width=16, height=16)
        try:
            want = [scene.uniforms(d) for d in scene.draws]
        except SingularMatrixError as exc:
            raised += 1
            with pytest.raises(SingularMatrixError, match=re.escape(str(exc))):
                nb._draw_uniforms(scene)
            continue
        for _ in range(2):  # (the second time, the normal matrices kept from the first)
            got = nb._draw_uniforms(scene)
            for (a, b), (c, d) in zip(got, want):
                assert a.dtype == c.dtype == b.dtype == d.dtype == F32
                assert np.array_equal(a, c) and np.array_equal(b, d)
    assert 10 <= raised < 60  # both kinds of case were met
