"""The GL backend against the reference: a real OpenGL (Mesa llvmpipe here) as the oracle.

What must agree exactly, and why (``docs/PIPELINE.md``, ``docs/GL-ORACLE.md``):

* coverage (which pixel centres a triangle owns, the tie rule (llvmpipe's: left and bottom edges own their centres, in the picture), 8-bit sub-pixel
  snapping) of every triangle llvmpipe does not clip. llvmpipe clips against all six planes
  with no guard band, so a triangle reaching outside the viewport gets new, differently
  rounded vertices there: only its union with its neighbours is compared;
* which primitive wins, where depths are not within the 24-bit quantisation of each other.

What may differ by a bounded amount: colour by one 8-bit step (llvmpipe's sRGB encoder is not
exactly rounded; ``float_target`` removes that), and on meshes of pixel-sized triangles by
more, because llvmpipe interpolates varyings with barycentrics of the *unsnapped* vertex
positions while the reference uses the snapped ones (both allowed by the GL specification).
"""

from __future__ import annotations

import sys
import time
import types

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import softraster as sr
from softraster import vmlib
from softraster.assets import asset
from softraster.backends import gl_backend
from softraster.errors import GLUnavailableError
from softraster.figures import figure_scene
from softraster.frame import NoPrimitiveIdsError
from softraster.mesh import SimpleMeshData, make_cylinder, to_indexed
from softraster.pipeline import vertex
from softraster.scene import Draw, OrbitCamera, Scene

D24 = (1 << 24) - 1
FIG12 = ["fig1-top", "fig2-default", "fig2-top", "fig2-bottom"]
FIG3 = ["fig3-lit-front", "fig3-lit-three-quarter", "fig3-lit-back",
        "fig3-normals-front", "fig3-normals-three-quarter", "fig3-normals-back"]


def gl_render(scene, ctx, **options):
    return gl_backend.render(scene, ctx=ctx, primitive_ids=True, **options)


def llvmpipe_clips(scene: Scene) -> np.ndarray:
    """``(T,) bool`` over all submitted triangles: has a vertex outside the view volume
    (``|x|, |y|, |z| > w``), so that a GL without a guard band clips it."""
    out = []
    for draw in scene.draws:
        pos = vertex.run_vertex_stage(draw.mesh, *scene.uniforms(draw)).pos_clip
        outside = np.any(np.abs(pos[:, :3]) > pos[:, 3:4], axis=1) | (pos[:, 3] <= 0)
        out.append(np.any(outside[draw.mesh.triangles()], axis=1))
    return np.concatenate(out) if out else np.zeros(0, bool)


def d24(depth: np.ndarray) -> np.ndarray:
    return np.rint(depth.astype(np.float64) * D24).astype(np.int64)


def compare(ref: sr.Frame, gl: sr.Frame, clipped: np.ndarray | None = None) -> dict:
    """Per-pixel agreement counts of two frames (``gl`` rendered with primitive ids).

    ``clipped``: ``(T,) bool`` triangles whose pixels are left out of ``prim_differ``.
    """
    r, g = ref.covered, gl.covered
    both = r & g
    strict = both.copy()
    if clipped is not None and clipped.any():
        strict &= ~clipped[np.maximum(ref.primitive, 0)] & ~clipped[np.maximum(gl.primitive, 0)]
    color = np.abs(ref.color.astype(int) - gl.color.astype(int)).max(axis=2)
    same = both & (ref.primitive == gl.primitive)
    return {
        "both": int(both.sum()), "only_ref": int((r & ~g).sum()), "only_gl": int((g & ~r).sum()),
        "prim_differ": int((strict & (ref.primitive != gl.primitive)).sum()),
        "prim_differ_clipped": int((both & ~strict & (ref.primitive != gl.primitive)).sum()),
        "max_color": int(color[both].max()) if both.any() else 0,
        "color_off_by_1": int((color[both] == 1).sum()),
        "color_off_more": int((color[both] > 1).sum()),
        "max_linear": float(np.abs(ref.linear - gl.linear).max(axis=2)[same].max()) if same.any() else 0.0,
        "max_depth_steps": int(np.abs(d24(ref.depth) - d24(gl.depth))[both].max()) if both.any() else 0,
        "clear_pixels_equal": bool(np.array_equal(ref.color[~r & ~g], gl.color[~r & ~g])),
    }


def report(name: str, stats: dict, seconds: float, gl: sr.Frame) -> None:
    print(f"\n{name}: {stats} gl_wall={seconds:.3f}s draw+finish={gl.extras['draw_seconds']:.3f}s "
          f"[{gl.renderer}]")


@pytest.fixture(scope="module")
def reference():
    """Reference frames, rendered once per figure for the whole module."""
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = sr.render(figure_scene(name), "numpy")
        return cache[name]
    return get


# -- (a) the exercise's figures --------------------------------------------------------------

@pytest.mark.gl
@pytest.mark.parametrize("float_target", [False, True], ids=["srgb8", "float"])
@pytest.mark.parametrize("name", FIG12)
def test_figures_1_2_match_reference(gl_ctx, reference, name, float_target):
    scene = figure_scene(name)
    ref = reference(name)
    t0 = time.perf_counter()
    gl = gl_render(scene, gl_ctx, float_target=float_target)
    seconds = time.perf_counter() - t0
    stats = compare(ref, gl, llvmpipe_clips(scene))
    report(f"{name} {'float' if float_target else 'srgb8'}", stats, seconds, gl)
    assert gl.extras["id_pass_depth_identical"]
    assert stats["both"] == int(ref.covered.sum()) > 0
    assert (stats["only_ref"], stats["only_gl"], stats["prim_differ"]) == (0, 0, 0)
    assert stats["clear_pixels_equal"]
    # one 8-bit step: llvmpipe's inexact sRGB encoder (srgb8), or float32 shader arithmetic
    # (normalize, fma) landing on the other side of a rounding boundary (float)
    assert stats["max_color"] <= 1
    # depths agree to 24-bit steps except on edge-on triangles, whose float32 depth plane
    # equations (llvmpipe) are ill-conditioned: seen up to 23 steps; 64 steps = 4e-6 is a
    # sanity bound that catches a wrong depth format or a row flip, not a precision claim
    assert stats["max_depth_steps"] <= 64


@pytest.mark.gl
@pytest.mark.parametrize("name", FIG3)
def test_figure_3_matches_reference(gl_ctx, reference, name):
    scene = figure_scene(name)
    ref = reference(name)
    t0 = time.perf_counter()
    gl = gl_render(scene, gl_ctx, float_target=True)
    seconds = time.perf_counter() - t0
    stats = compare(ref, gl, llvmpipe_clips(scene))
    report(f"{name} float", stats, seconds, gl)
    assert (stats["only_ref"], stats["only_gl"]) == (0, 0)
    # a different winner only where the two surfaces' depths are within 24-bit rounding
    # (interpolation rounding may swap them: docs/PIPELINE.md, "Where two correct implementations may differ")
    swapped = ref.covered & (ref.primitive != gl.primitive)
    assert np.abs(d24(ref.depth) - d24(gl.depth))[swapped].max(initial=0) <= 2
    assert swapped.sum() <= 20  # seen: 2 to 7 pixels a view
    # llvmpipe interpolates varyings from unsnapped vertex positions, the reference from
    # snapped ones: on pixel-sized triangles that moves barycentrics by up to a few percent
    # (seen: 0.014 in a normal's component; 16 sRGB codes where the value is near 0)
    assert stats["max_linear"] <= 0.03


# -- (b) random triangles: the tie rule and the snapping ---------------------------------------

#: Single triangles in GL window coordinates (pixels, y up) on a 16 x 16 target, each with
#: one edge running exactly through a line of pixel centres.
TIE_CASES = {
    "vertical-edge-triangle-right": ([(4.5, 1.2), (4.5, 12.7), (11.1, 6.3)], None),
    "vertical-edge-triangle-left": ([(4.5, 1.2), (4.5, 12.7), (0.2, 6.3)], None),
    "horizontal-edge-triangle-above": ([(1.2, 4.5), (12.7, 4.5), (6.3, 11.1)], None),
    "horizontal-edge-triangle-below": ([(1.2, 4.5), (12.7, 4.5), (6.3, 0.2)], None),
    # the smallest case hypothesis found: legs on pixel-centre lines, corner on centre (0, 0)
    "corner-on-a-centre": ([(0.5, 0.5), (1.5, 0.5), (0.5, 1.5)], None),
}


@pytest.mark.gl
@pytest.mark.parametrize("name", [pytest.param(k, marks=m or ()) for k, (_, m) in TIE_CASES.items()])
def test_tie_rule_single_edges(gl_ctx, name):
    corners = TIE_CASES[name][0]
    size = 16
    pos = np.array([(2 * x / size - 1, 2 * y / size - 1, 0.0) for x, y in corners], np.float32)
    mesh = SimpleMeshData(pos, np.ones_like(pos), np.tile(np.float32([0, 0, 1]), (3, 1)))
    scene = Scene([Draw(mesh)], width=size, height=size, camera=vmlib.identity(), projection=vmlib.identity(),
                  cull_back_faces=False)
    ref, gl = sr.render(scene, "numpy"), gl_render(scene, gl_ctx)
    differ = np.argwhere(ref.covered != gl.covered)
    assert differ.size == 0, f"covered by one only (row, col; row 0 at the top): {differ.tolist()}"


W, H = 128, 64  # powers of two: a vertex on the 1/256 px grid is exact in NDC and window space
SUB = 256


def ndc(sub_x, sub_y):
    """Window position in 1/256 px (GL orientation, y up) -> NDC, exactly."""
    return 2.0 * sub_x / (W * SUB) - 1.0, 2.0 * sub_y / (H * SUB) - 1.0


@st.composite
def grid_coord(draw, limit):
    """A window coordinate in 1/256 px, inside [0, limit]: often on a pixel centre or edge."""
    kind = draw(st.sampled_from(["centre", "edge", "grid"]))
    if kind == "grid":
        return draw(st.integers(0, limit * SUB))
    i = draw(st.integers(0, limit - 1))
    return i * SUB + (SUB // 2 if kind == "centre" else 0)


@st.composite
def triangle_group(draw):
    """One to two triangles, as ``[(x, y), (x, y), (x, y)]`` in 1/256 px.

    Shapes: a free triangle; an axis-aligned right triangle whose legs lie on pixel-centre
    lines (``x = i + 0.5``, ``y = j + 0.5``: every centre on them is a tie); or a rectangle on
    pixel-centre lines split along a diagonal, whose two halves must share each centre on the
    diagonal exactly once.
    """
    shape = draw(st.sampled_from(["free", "right", "quad"]))
    if shape == "free":
        return [[(draw(grid_coord(W)), draw(grid_coord(H))) for _ in range(3)]]
    cx = sorted(draw(st.lists(st.integers(0, W - 1), min_size=2, max_size=2, unique=True)))
    cy = sorted(draw(st.lists(st.integers(0, H - 1), min_size=2, max_size=2, unique=True)))
    (x0, x1), (y0, y1) = [[i * SUB + SUB // 2 for i in c] for c in (cx, cy)]
    if shape == "right":
        corner = draw(st.sampled_from([(x0, y0), (x1, y0), (x0, y1), (x1, y1)]))
        other_x, other_y = x0 + x1 - corner[0], y0 + y1 - corner[1]
        return [[corner, (other_x, corner[1]), (corner[0], other_y)]]
    if draw(st.booleans()):
        return [[(x0, y0), (x1, y0), (x1, y1)], [(x0, y0), (x1, y1), (x0, y1)]]
    return [[(x0, y0), (x1, y0), (x0, y1)], [(x1, y0), (x1, y1), (x0, y1)]]


def build_scene(groups, draw_, depth_test, cull, shading, split, indexed, z_flat):
    """One scene of the triangles in ``groups``, each triangle in its own depth slab.

    Triangle ``k`` lies within ``[c_k - 0.04, c_k + 0.04]`` in NDC z with slabs 0.1 apart, in
    a random order: no two triangles have near-equal depths, so which one wins is decided
    by depth alone (never by rounding) and both renderers must agree on it. With ``z_flat``
    every triangle is at the same constant depth: the earlier one wins (``GL_LESS``).
    """
    tris = [t for g in groups for t in g]
    n = len(tris)
    order = draw_(st.permutations(range(n)))
    rng = np.random.default_rng(draw_(st.integers(0, 2**32 - 1)))
    pos, col, nrm = [], [], []
    for k, tri in enumerate(tris):
        if draw_(st.booleans()):  # random orientation: front or back facing
            tri = tri[::-1]
        centre = -0.8 + 0.1 * order[k]
        for x, y in tri:
            z = 0.3 if z_flat else centre + rng.uniform(-0.04, 0.04)
            pos.append((*ndc(x, y), z))
        col.append(rng.uniform(0, 1, (3, 3)))
        # normals in one hemisphere: their interpolation never nears zero length
        v = rng.normal(size=(3, 3)) + (0.0, 0.0, 2.5)
        nrm.append(v / np.linalg.norm(v, axis=1, keepdims=True))
    pos = np.array(pos, np.float32)
    col, nrm = np.concatenate(col).astype(np.float32), np.concatenate(nrm).astype(np.float32)
    cut = 3 * (n // 2 if split and n > 1 else n)
    draws = []
    for lo, hi in ((0, cut), (cut, 3 * n)):
        if hi > lo:
            mesh = SimpleMeshData(pos[lo:hi], col[lo:hi], nrm[lo:hi])
            draws.append(Draw(to_indexed(mesh) if indexed else mesh, shading=shading))
    return Scene(draws, width=W, height=H, camera=vmlib.identity(), projection=vmlib.identity(),
                 depth_test=depth_test, cull_back_faces=cull)


def check_random_scene(ctx, scene, exact_colour=True):
    ref = sr.render(scene, "numpy")
    for float_target in (False, True):
        gl = gl_render(scene, ctx, float_target=float_target)
        covered = ref.covered | gl.covered
        differ = covered & (ref.primitive != gl.primitive)
        if differ.any():
            ys, xs = np.nonzero(differ)
            pix = [(int(x), int(H - 1 - y), int(ref.primitive[y, x]), int(gl.primitive[y, x]))
                   for y, x in zip(ys[:8], xs[:8])]
            pytest.fail(f"{differ.sum()} pixels differ (GL x, GL y, ref prim, gl prim): {pix}")
        if exact_colour:
            # one step: llvmpipe's sRGB encoder, or float32 shading rounding
            assert np.abs(ref.color.astype(int) - gl.color.astype(int)).max() <= 1


SCENE_ARGS = dict(depth_test=st.booleans(), cull=st.booleans(), shading=st.sampled_from(["lit", "normals"]),
                  split=st.booleans(), indexed=st.booleans())  # random GL state and draw layout


@pytest.mark.gl
@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(groups=st.lists(triangle_group(), min_size=1, max_size=5), data=st.data(), z_flat=st.booleans(), **SCENE_ARGS)
def test_random_triangles_on_the_subpixel_grid(gl_ctx, groups, data, z_flat, depth_test, cull, shading, split,
                                               indexed):
    """Vertices on the 1/256 px grid (many on pixel centres and edges): identical coverage and
    winners, colour within one step."""
    scene = build_scene(groups, data.draw, depth_test, cull, shading, split, indexed, z_flat)
    check_random_scene(gl_ctx, scene)


@pytest.mark.gl
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(coords=st.lists(st.tuples(st.floats(0.5, W - 0.5), st.floats(0.5, H - 0.5)), min_size=3, max_size=24),
       data=st.data(), **SCENE_ARGS)
def test_random_triangles_off_grid(gl_ctx, coords, data, depth_test, cull, shading, split, indexed):
    """Arbitrary float vertices: the snap to 1/256 px (round to nearest) must be llvmpipe's.

    Colour is not compared: off the grid llvmpipe interpolates from the unsnapped positions.
    """
    k = len(coords) // 3
    groups = [[[(x * SUB, y * SUB) for x, y in coords[3 * i:3 * i + 3]]] for i in range(k)]
    scene = build_scene(groups, data.draw, depth_test, cull, shading, split, indexed, z_flat=False)
    check_random_scene(gl_ctx, scene, exact_colour=False)


# -- (c) the clear colour -----------------------------------------------------------------------

@pytest.mark.gl
@pytest.mark.parametrize("float_target", [False, True], ids=["srgb8", "float"])
def test_clear_02_reads_124(gl_ctx, float_target):
    frame = gl_backend.render(Scene([], width=16, height=8), ctx=gl_ctx, float_target=float_target)
    assert np.all(frame.color == 124)
    assert np.all(frame.depth == 1.0) and frame.primitive is None  # not asked for, so not known
    assert frame.extras["primitive_ids"] is False
    with pytest.raises(NoPrimitiveIdsError, match="primitive_ids=True"):
        frame.covered
    assert np.all(gl_backend.render(Scene([], width=16, height=8), ctx=gl_ctx, primitive_ids=True).primitive == -1)
    linear = gl_backend.render(Scene([], width=16, height=8, srgb=False), ctx=gl_ctx, float_target=float_target)
    assert np.all(linear.color == 51)  # round(0.2 * 255), no encoding


@pytest.mark.gl
def test_clear_check_catches_the_mesa_srgb_clear_bug(gl_ctx):
    """Clearing with GL_FRAMEBUFFER_SRGB off, then on (the order the backend avoids): where
    the second clear comes out unencoded, the backend's check must say so."""
    with gl_ctx:
        tex = gl_ctx.texture((4, 4), 4, internal_format=gl_backend.GL_SRGB8_ALPHA8)
        fbo = gl_ctx.framebuffer([tex])
        try:
            fbo.use()
            gl_ctx.disable_direct(gl_backend.GL_FRAMEBUFFER_SRGB)
            fbo.clear(0.2, 0.2, 0.2, 1.0)
            gl_ctx.enable_direct(gl_backend.GL_FRAMEBUFFER_SRGB)
            fbo.clear(0.2, 0.2, 0.2, 1.0)
            got = np.frombuffer(fbo.read(viewport=(0, 0, 1, 1), components=3), np.uint8)
            if np.all(got == 124):  # this GL has no such bug: the check must pass
                gl_backend._check_clear(fbo, Scene([]), float_target=False)
            else:
                assert np.all(got == 51), got
                with pytest.raises(gl_backend.GLCheckError, match="sRGB clear bug"):
                    gl_backend._check_clear(fbo, Scene([]), float_target=False)
        finally:
            gl_ctx.detect_framebuffer(0).use()
            fbo.release()
            tex.release()


# -- (d) no OpenGL ------------------------------------------------------------------------------

def fake_moderngl(monkeypatch, error: Exception):
    """Stand in for moderngl (installed or not) with one whose context factory fails."""
    def refuse(*args, **kwargs):
        raise error

    monkeypatch.setitem(sys.modules, "moderngl", types.SimpleNamespace(create_context=refuse))


def test_no_context_raises_gl_unavailable(monkeypatch):
    fake_moderngl(monkeypatch, Exception("eglInitialize failed (simulated)"))
    with pytest.raises(GLUnavailableError) as err:
        sr.render(Scene([], width=4, height=4), "gl")
    msg = str(err.value)
    assert "eglInitialize failed (simulated)" in msg
    assert "apt-get install -y --no-install-recommends libegl1 libgl1-mesa-dri libopengl0 libgl1" in msg
    assert "pip install 'softraster[gl]'" in msg


def test_no_context_names_the_missing_libraries(monkeypatch):
    from softraster import gl_context

    fake_moderngl(monkeypatch, OSError("no EGL (simulated)"))
    # libraries that exist nowhere stand in for missing ones (the real ones may be installed)
    monkeypatch.setattr(gl_context, "_LIBRARIES", (("libsoftraster-absent-egl.so.1", "libegl1"),))
    monkeypatch.setattr(gl_context, "_DRI_DRIVER", "softraster_absent_dri.so")
    with pytest.raises(GLUnavailableError, match=r"missing: libsoftraster-absent-egl\.so\.1 \(libegl1\), "
                       r"softraster_absent_dri\.so \(libgl1-mesa-dri\)"):
        gl_context.create_context()


def test_no_moderngl_raises_gl_unavailable(monkeypatch):
    monkeypatch.setitem(sys.modules, "moderngl", None)  # makes `import moderngl` fail
    with pytest.raises(GLUnavailableError, match="pip install 'softraster\\[gl\\]'"):
        sr.render(Scene([], width=4, height=4), "gl")


# -- the framebuffer, the seed's locations, contexts, many draws, direct upload -----------------

@pytest.mark.gl
def test_framebuffer_is_srgb8_with_24_bit_depth(gl_ctx):
    frame = gl_backend.render(Scene([], width=8, height=8), ctx=gl_ctx)
    assert frame.extras["attachments"] == {"color_encoding": "srgb", "color_red_bits": 8, "depth_bits": 24}


@pytest.mark.gl
def test_uniform_at_a_moved_location_is_refused(gl_ctx):
    moved = asset("shaders/default.frag").read_text().replace("location = 2 ) uniform vec3 uLightDir",
                                                                          "location = 7 ) uniform vec3 uLightDir")
    with gl_ctx, pytest.raises(gl_backend.GLCheckError, match="uLightDir is at location 7"):
        gl_backend._program(gl_ctx, moved)


def small_cylinder_scene(width=96, height=64):
    cyl = make_cylinder(True, 12, (0.7, 0.5, 0.3), vmlib.make_rotation_z(np.pi / 2) @ vmlib.make_scaling(2, 0.5, 0.5))
    return Scene([Draw(to_indexed(cyl))], width=width, height=height, camera=OrbitCamera(0.4, 0.5, 8.0))


@pytest.mark.gl
def test_own_context_then_shared_context(gl_ctx):
    """A render on its own context (created, made current, released) must leave a caller's
    context working: moderngl does not make a context current again by itself."""
    scene = small_cylinder_scene()
    first = gl_backend.render(scene, ctx=gl_ctx)
    own = gl_backend.render(scene)  # a fresh context of its own
    again = gl_backend.render(scene, ctx=gl_ctx)
    assert np.array_equal(first.color, own.color) and np.array_equal(first.color, again.color)
    assert np.array_equal(first.depth, again.depth)
    assert (first.color != 124).any()


@pytest.mark.gl
def test_many_draws_share_one_mesh_upload(gl_ctx):
    """A small roll: 100 draws of one mesh object upload it once and match the reference."""
    cyl = to_indexed(make_cylinder(True, 8, (0.8, 0.8, 0.8)))
    offsets = (np.arange(10) - 4.5) * 3.0
    draws = [Draw(cyl, vmlib.make_translation((x, 0.0, z))) for z in offsets for x in offsets]
    scene = Scene(draws, width=160, height=90, camera=OrbitCamera(0.3, 0.9, 45.0))
    calls = []
    gl = gl_render(scene, gl_ctx, float_target=True, progress=lambda done, total: calls.append((done, total)))
    assert gl.extras["meshes_uploaded"] == 1
    assert calls[-1] == (100, 100) and len(calls) == 100
    ref = sr.render(scene, "numpy")
    stats = compare(ref, gl, llvmpipe_clips(scene))
    assert (stats["only_ref"], stats["only_gl"], stats["prim_differ"]) == (0, 0, 0)
    assert stats["max_color"] <= 1  # float32 shading rounding


@pytest.mark.gl
def test_direct_comp3811bin_upload(gl_ctx, tmp_path):
    comp = pytest.importorskip("softraster.formats.comp3811bin")
    from softraster.errors import MeshFormatError

    mesh = small_cylinder_scene().draws[0].mesh
    path = tmp_path / "cyl.comp3811bin"
    comp.save_comp3811bin(path, mesh)
    loaded = comp.load_comp3811bin(path, indexed=True)
    scene = small_cylinder_scene().replace(draws=[Draw(loaded)])
    with gl_ctx:  # buffer reads map the buffer: the context must be current
        glmesh = gl_backend.upload_comp3811bin_direct(gl_ctx, path)
        try:
            assert (glmesh.vertex_count, glmesh.index_count) == (loaded.vertex_count, loaded.indices.size)
            assert glmesh.indices.read() == loaded.indices.tobytes()
            assert glmesh.positions.read() == loaded.positions.tobytes()
            assert glmesh.colors.read() == loaded.colors.tobytes()
            assert glmesh.normals.read() == loaded.normals.tobytes()
            direct = gl_backend.render(scene, ctx=gl_ctx, gl_meshes={loaded: glmesh})
            assert direct.extras["meshes_uploaded"] == 0
            assert np.array_equal(direct.color, gl_backend.render(scene, ctx=gl_ctx).color)
        finally:
            glmesh.release()
    data = bytearray(path.read_bytes())
    data[comp.HEADER_SIZE:comp.HEADER_SIZE + 4] = (10**6).to_bytes(4, "little")  # indices[0] out of range
    bad = tmp_path / "bad.comp3811bin"
    bad.write_bytes(bytes(data))
    with gl_ctx, pytest.raises(MeshFormatError, match=r"indices\[0\] = 1000000"):
        gl_backend.upload_comp3811bin_direct(gl_ctx, bad)
