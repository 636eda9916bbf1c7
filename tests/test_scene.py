"""The scene model (``softraster.scene``): validation, the orbit camera, the light, the defaults of ``docs/SCENES.md``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import softraster as sr
from softraster import vmlib
from softraster.errors import SceneError, SingularMatrixError
from softraster.testing import strategies as sst
from softraster.testing import triangle_soup

F32 = np.float32
EPS32 = float(np.finfo(F32).eps)
PROPS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
MESH = triangle_soup(np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0, 0.5, 0]], F32))


# --- validation: a SceneError naming the field -------------------------------------------

BAD = {
    "shading": (lambda: sr.Draw(MESH, shading="phong"), "Draw.shading"),
    "shading None": (lambda: sr.Draw(MESH, shading=None), "Draw.shading"),
    "mesh": (lambda: sr.Draw("cylinder.obj"), "Draw.mesh"),
    "model2world shape": (lambda: sr.Draw(MESH, model2world=np.eye(3)), "Draw.model2world"),
    "model2world NaN": (lambda: sr.Draw(MESH, model2world=np.diag([1.0, np.nan, 1, 1])), "Draw.model2world"),
    "model2world overflows float32": (lambda: sr.Draw(MESH, model2world=np.diag([1e39, 1, 1, 1])), "Draw.model2world"),
    "camera shape": (lambda: sr.Scene(camera=np.eye(4)[:3]), "Scene.camera"),
    "camera inf": (lambda: sr.Scene(camera=np.full((4, 4), np.inf)), "Scene.camera"),
    "projection shape": (lambda: sr.Scene(projection=np.zeros(16)), "Scene.projection"),
    "projection NaN": (lambda: sr.Scene(projection=np.full((4, 4), np.nan)), "Scene.projection"),
    "draws": (lambda: sr.Scene(draws=[MESH]), "Scene.draws[0]"),
    "width huge": (lambda: sr.Scene(width=100000, height=100000), "Scene.width"),
    "width 0": (lambda: sr.Scene(width=0), "Scene.width"),
    "height 0": (lambda: sr.Scene(height=0), "Scene.height"),
    "height negative": (lambda: sr.Scene(height=-720), "Scene.height"),
    "width float": (lambda: sr.Scene(width=640.0), "Scene.width"),
    "width bool": (lambda: sr.Scene(width=True), "Scene.width"),
    "too many pixels": (lambda: sr.Scene(width=16384, height=16384), "16384 x 16384"),
    "clear colour NaN": (lambda: sr.Scene(clear_color=(np.nan, 0, 0)), "Scene.clear_color"),
    "clear colour shape": (lambda: sr.Scene(clear_color=(0.2, 0.2)), "Scene.clear_color"),
    "light": (lambda: sr.Scene(light=(-1, 1, 0.5)), "Scene.light"),
    "depth_test": (lambda: sr.Scene(depth_test="yes"), "Scene.depth_test"),
    "cull_back_faces": (lambda: sr.Scene(cull_back_faces=1), "Scene.cull_back_faces"),
    "srgb": (lambda: sr.Scene(srgb=None), "Scene.srgb"),
    "camera phi inf": (lambda: sr.OrbitCamera(phi=np.inf), "OrbitCamera.phi"),
    "camera theta NaN": (lambda: sr.OrbitCamera(theta=np.nan), "OrbitCamera.theta"),
    "camera radius inf": (lambda: sr.OrbitCamera(radius=-np.inf), "OrbitCamera.radius"),
    "light direction zero": (lambda: sr.DirectionalLight(direction=(0, 0, 0)), "DirectionalLight.direction"),
    "light direction NaN": (lambda: sr.DirectionalLight(direction=(0, np.nan, 1)), "DirectionalLight.direction"),
    "light direction shape": (lambda: sr.DirectionalLight(direction=(0, 1)), "DirectionalLight.direction"),
    "light diffuse inf": (lambda: sr.DirectionalLight(diffuse=(np.inf, 1, 1)), "DirectionalLight.diffuse"),
    "light ambient shape": (lambda: sr.DirectionalLight(ambient=0.05), "DirectionalLight.ambient"),
    "replace re-validates": (lambda: sr.Scene().replace(width=0), "Scene.width"),
}

# Found by these tests (they escaped validation with a bare NumPy/Python error, or none at
# all, until the scene model was fixed): each must now raise a SceneError naming the field,
# or be accepted and usable.
BAD_UNHANDLED = {
    "model2world not numbers": (lambda: sr.Draw(MESH, model2world="identity"), "Draw.model2world"),
    "camera not numbers": (lambda: sr.Scene(camera="orbit"), "Scene.camera"),
    "draws not a sequence": (lambda: sr.Scene(draws=5), "Scene.draws"),
    "camera phi not a number": (lambda: sr.OrbitCamera(phi="0.5"), "OrbitCamera.phi"),
    "camera radius overflows float32": (lambda: sr.OrbitCamera(radius=1e39), "OrbitCamera.radius"),
    "light direction overflows when squared": (lambda: sr.DirectionalLight(direction=(1e20, 0, 0)), "DirectionalLight.direction"),
    "light direction underflows when squared": (lambda: sr.DirectionalLight(direction=(1e-25, 0, 0)), "DirectionalLight.direction"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_invalid_input_raises_scene_error_naming_the_field(case):
    make, field = BAD[case]
    with pytest.raises(SceneError) as info, np.errstate(over="ignore"):
        make()
    assert field in str(info.value)
    assert isinstance(info.value, ValueError)  # every softraster input error is a ValueError


@pytest.mark.parametrize("case", list(BAD_UNHANDLED))
def test_formerly_unhandled_input_raises_scene_error_naming_the_field_or_works(case):
    make, field = BAD_UNHANDLED[case]
    with np.errstate(all="ignore"):  # (float32 overflow warnings are not the point)
        try:
            made = make()
        except SceneError as exc:
            assert field in str(exc)
            return
        except Exception as exc:  # noqa: BLE001 - the point: the wrong kind of error
            pytest.fail(f"{type(exc).__name__} without the field: {exc}")
        # accepted: then it must at least be usable (finite camera, unit light direction)
        if isinstance(made, sr.OrbitCamera):
            assert np.all(np.isfinite(made.world2camera)), made.world2camera
        elif isinstance(made, sr.DirectionalLight):
            assert abs(float(np.linalg.norm(made.direction.astype(np.float64))) - 1) < 1e-6
        else:
            pytest.fail(f"accepted: {made!r}")


def test_light_directions_of_extreme_but_float32_safe_size_are_normalised():
    for v in ((1e15, 0, 0), (0, 3e-18, 4e-18), (-1e-10, 1e-10, 0.5e-10)):
        d = sr.DirectionalLight(direction=v).direction
        want = np.array(v, np.float64) / np.linalg.norm(np.array(v, np.float64))
        np.testing.assert_allclose(d, want, rtol=0, atol=4 * EPS32)


def test_a_singular_model2world_raises_at_render():
    flat = sr.Draw(MESH, model2world=vmlib.make_scaling(1, 1, 0))  # accepted when built
    scene = sr.Scene([sr.Draw(MESH), flat], width=8, height=8)
    with pytest.raises(SingularMatrixError):
        sr.render(scene, "numpy")
    with pytest.raises(SingularMatrixError):
        flat.normal_matrix()


def test_a_singular_model2world_error_names_the_field():
    scene = sr.Scene([sr.Draw(MESH), sr.Draw(MESH, model2world=vmlib.make_scaling(1, 1, 0))], width=8, height=8)
    with pytest.raises(SingularMatrixError) as info:
        sr.render(scene, "numpy")
    assert "model2world" in str(info.value) or "draws[1]" in str(info.value)


def test_inputs_are_converted_to_float32():
    d = sr.Draw(MESH, model2world=np.eye(4, dtype=np.float64).tolist())
    assert d.model2world.dtype == np.float32 and d.model2world.shape == (4, 4)
    s = sr.Scene(camera=np.eye(4, dtype=int), projection=np.eye(4), clear_color=[0, 0.5, 1])
    assert s.world2camera.dtype == np.float32 and s.projection_matrix.dtype == np.float32
    assert s.clear_color.dtype == np.float32
    assert sr.Scene(width=np.int64(32), height=np.int32(16)).width == 32
    assert sr.Scene(draws=sr.Draw(MESH)).draws[0].mesh is MESH  # a single Draw becomes a tuple


# --- the orbit camera --------------------------------------------------------------------


def t64(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def rx64(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def ry64(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]])


@PROPS
@given(sst.orbit_cameras())
def test_orbit_camera_is_translate_rotate_x_rotate_y(cam):
    got = cam.world2camera
    assert got.dtype == np.float32 and got.shape == (4, 4)
    want = t64(0, 0, -cam.radius) @ rx64(cam.theta) @ ry64(cam.phi)
    # float32 sines and cosines and two float32 matrix products: a few ulp of each entry's size
    np.testing.assert_allclose(got, want, rtol=0, atol=8 * EPS32 * max(1.0, cam.radius))


@PROPS
@given(sst.orbit_cameras())
def test_orbit_camera_sits_at_its_radius_looking_at_the_origin(cam):
    m = cam.world2camera.astype(np.float64)
    eye_world = np.linalg.solve(m, [0, 0, 0, 1])[:3]
    want = cam.radius * np.array([-math.sin(cam.phi) * math.cos(cam.theta), math.sin(cam.theta),
                                  math.cos(cam.phi) * math.cos(cam.theta)])
    np.testing.assert_allclose(eye_world, want, rtol=0, atol=16 * EPS32 * cam.radius)
    np.testing.assert_allclose(m @ [0, 0, 0, 1], [0, 0, -cam.radius, 1], rtol=0, atol=8 * EPS32 * cam.radius)


def test_orbit_camera_named_views():
    """docs/SCENES.md: the default view looks down -z from (0, 0, 10); the figures' "top" view
    (0, pi/3, 20) looks down on the scene from above (+y)."""
    np.testing.assert_array_equal(sr.OrbitCamera().world2camera, vmlib.make_translation((0, 0, -10)))
    eye = np.linalg.solve(sr.OrbitCamera(0.0, np.pi / 3, 20.0).world2camera.astype(np.float64), [0, 0, 0, 1])[:3]
    np.testing.assert_allclose(eye, [0, 20 * math.sin(math.pi / 3), 20 * math.cos(math.pi / 3)], atol=1e-5)


# --- the light, the defaults -------------------------------------------------------------


@PROPS
@given(st.tuples(*[st.floats(-100, 100)] * 3).filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_light_direction_is_normalised(v):
    d = sr.DirectionalLight(direction=v).direction
    assert d.dtype == np.float32
    v32 = np.array(v, F32).astype(np.float64)
    np.testing.assert_allclose(d, v32 / np.linalg.norm(v32), rtol=0, atol=4 * EPS32)


def test_defaults_are_the_exercise_program_setup():
    s = sr.Scene()
    assert (s.width, s.height) == (1280, 720)
    assert s.draws == ()
    assert s.depth_test and s.cull_back_faces and s.srgb
    np.testing.assert_array_equal(s.clear_color, np.full(3, F32(0.2)))
    assert isinstance(s.camera, sr.OrbitCamera) and (s.camera.phi, s.camera.theta, s.camera.radius) == (0, 0, 10)
    want_dir = np.array([-1, 1, 0.5]) / np.linalg.norm([-1, 1, 0.5])
    np.testing.assert_allclose(s.light.direction, want_dir, rtol=0, atol=2 * EPS32)
    np.testing.assert_array_equal(s.light.diffuse, np.array([0.9, 0.9, 0.6], F32))
    np.testing.assert_array_equal(s.light.ambient, np.full(3, F32(0.05)))
    np.testing.assert_array_equal(sr.Draw(MESH).model2world, np.eye(4, dtype=F32))
    assert sr.Draw(MESH).shading == "lit"


@pytest.mark.parametrize("size", [(1280, 720), (640, 480), (100, 300)])
def test_default_projection_is_60_degrees_planes_01_and_100(size):
    w, h = size
    p = sr.Scene(width=w, height=h).projection_matrix
    assert p.dtype == np.float32
    np.testing.assert_array_equal(p, vmlib.make_perspective_projection(np.radians(60.0), w / h, 0.1, 100.0))
    s, n, f = math.sqrt(3.0), 0.1, 100.0  # 1 / tan(30 degrees)
    want = np.zeros((4, 4))
    want[0, 0], want[1, 1] = s / (w / h), s
    want[2, 2], want[2, 3], want[3, 2] = -(f + n) / (f - n), -2 * f * n / (f - n), -1
    np.testing.assert_allclose(p, want, rtol=4 * EPS32, atol=0)


def test_given_projection_is_used_and_uniforms_compose_in_order():
    proj = vmlib.make_perspective_projection(1.0, 2.0, 0.5, 50.0)
    model = vmlib.make_translation((1, 2, 3)) @ vmlib.make_scaling(2, 2, 2)
    cam = sr.OrbitCamera(0.3, 0.2, 7.0)
    s = sr.Scene([sr.Draw(MESH, model2world=model)], camera=cam, projection=proj)
    np.testing.assert_array_equal(s.projection_matrix, proj)
    pcw, nmat = s.uniforms(s.draws[0])
    want = proj.astype(np.float64) @ cam.world2camera.astype(np.float64) @ model.astype(np.float64)
    np.testing.assert_allclose(pcw, want, rtol=0, atol=16 * EPS32 * np.abs(want).max())
    np.testing.assert_allclose(nmat, np.eye(3) / 2, rtol=0, atol=EPS32)  # inverse transpose of 2 I


# --- any valid scene renders into a well-formed frame ------------------------------------


@settings(PROPS, max_examples=25)
@given(sst.scenes())
def test_random_scenes_render_to_well_formed_frames(scene):
    f = sr.render(scene, "numpy")
    h, w = scene.height, scene.width
    assert f.color.shape == (h, w, 3) and f.color.dtype == np.uint8
    assert f.linear.shape == (h, w, 3) and f.linear.dtype == np.float32
    assert f.depth.shape == (h, w) and f.depth.dtype == np.float32
    assert np.all((f.linear >= 0) & (f.linear <= 1))
    counts = [d.mesh.triangle_count for d in scene.draws]
    np.testing.assert_array_equal(f.draw_offsets, np.concatenate([[0], np.cumsum(counts)]))
    assert f.primitive.min() >= -1 and f.primitive.max() < sum(counts)
    cov = f.covered
    clear = np.clip(scene.clear_color, 0, 1).astype(F32)
    np.testing.assert_array_equal(f.linear[~cov], np.broadcast_to(clear, f.linear[~cov].shape))
    if scene.depth_test:
        assert np.all(f.depth[cov] < 1.0)  # GL_LESS against the cleared 1.0
        np.testing.assert_array_equal(f.depth[~cov], 1.0)
    else:
        np.testing.assert_array_equal(f.depth, 1.0)


# --- softraster.testing.strategies keep their promises -----------------------------------


@PROPS
@given(sst.affine_transforms(max_condition=100.0))
def test_affine_transforms_are_invertible_affine_and_well_conditioned(m):
    assert m.dtype == np.float32 and m.shape == (4, 4)
    np.testing.assert_array_equal(m[3], [0, 0, 0, 1])
    assert sst.condition_number(m) <= 100.0
    inv = vmlib.invert(m).astype(np.float64)
    np.testing.assert_allclose(inv @ m.astype(np.float64), np.eye(4), rtol=0, atol=1e-4)


@PROPS
@given(sst.affine_transforms(shear=False, mirror=False, max_translation=0.0))
def test_affine_transforms_options_restrict_the_family(m):
    m3 = m[:3, :3].astype(np.float64)
    assert np.linalg.det(m3) > 0  # no mirror
    np.testing.assert_array_equal(m[:3, 3], 0)  # no translation
    # rotation @ diagonal scale: the columns are orthogonal
    gram = m3.T @ m3
    np.testing.assert_allclose(gram - np.diag(np.diag(gram)), 0, atol=1e-4 * np.abs(gram).max())


@PROPS
@given(sst.image_sizes.flatmap(lambda s: st.tuples(st.just(s), sst.fixed_point_triangles(*s, margin_px=0))))
def test_fixed_point_triangles_are_proper_and_in_range(args):
    (w, h), tri = args
    assert tri.dtype == np.int64 and tri.shape == (3, 2)
    (ax, ay), (bx, by), (cx, cy) = tri.tolist()
    assert (bx - ax) * (cy - ay) - (by - ay) * (cx - ax) != 0
    assert tri[:, 0].min() >= 0 and tri[:, 0].max() <= 256 * w
    assert tri[:, 1].min() >= 0 and tri[:, 1].max() <= 256 * h


@PROPS
@given(sst.image_sizes.flatmap(lambda s: sst.fans(*s)))
def test_fans_go_round_their_centre_once(fan):
    centre, ring = fan
    rel = ring - centre
    turns = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
    steps = np.diff(np.concatenate([turns, [turns[0] + 2 * np.pi]]))
    assert np.all(steps > 0) and np.all(steps < np.pi)
    nxt = np.roll(rel, -1, axis=0)
    assert np.all(rel[:, 0] * nxt[:, 1] - rel[:, 1] * nxt[:, 0] > 0)


@PROPS
@given(sst.meshes(max_triangles=6))
def test_meshes_are_valid_simple_mesh_data(mesh):
    assert isinstance(mesh, sr.SimpleMeshData)
    assert 1 <= mesh.triangle_count <= 6
    assert np.all(np.isfinite(mesh.positions)) and np.all((mesh.colors >= 0) & (mesh.colors <= 1))
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1, atol=1e-6)
    if mesh.is_indexed:
        assert mesh.indices.max() < mesh.vertex_count


# Hypothesis's own health checks on (filter_too_much among them): a scene draws dozens of unit
# vectors, so a strategy that rejects even a few per cent of them (zero vectors, which Hypothesis
# favours) makes whole scenes rare; 200 of them at once fail the check unless none is rejected
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.large_base_example])
@given(st.lists(sst.unit_vectors(), min_size=200, max_size=200))
def test_unit_vectors_are_drawn_without_rejections(vectors):
    np.testing.assert_allclose(np.linalg.norm(vectors, axis=1), 1, atol=1e-6)


# ---- reprs: short enough to read in a test failure -------------------------------------------


def test_reprs_show_sizes_and_key_values_not_arrays():
    from softraster.figures import figure_scene

    roll = figure_scene("fig4-roll")
    text = repr(roll)
    assert len(text) < 300 and "array" not in text
    for part in ("1280x720", "400 draws (400 lit) of 1 mesh", "69,188,800 triangles",
                 "camera=OrbitCamera(phi=0, theta=0.75, radius=60)", "projection=default", "ambient=0.05",
                 "clear=0.2", "depth test, culling, sRGB"):
        assert part in text
    assert repr(roll.draws[0]) == ("Draw(indexed mesh of 86,488 vertices, 172,972 triangles, "
                                   "model2world=translate(-23.75, 0, -23.75), shading='lit')")
    odd = sr.Draw(roll.draws[0].mesh, renormalize=False, output_gamma=2.2, normal_matrix_override=2 * np.eye(3))
    assert repr(odd).endswith("model2world=identity, shading='lit', normal_matrix_override=[(2, 0, 0), (0, 2, 0), "
                              "(0, 0, 2)], renormalize=False, output_gamma=2.2)")
    flat = sr.Scene([], camera=np.eye(4), projection=np.eye(4), depth_test=False, srgb=False)
    assert "camera=matrix identity, projection=identity" in repr(flat) and "no depth test, culling, no sRGB" in repr(flat)
    small = figure_scene("fig2-top", width=160, height=90)
    frame = sr.render(small, tolerance=True)
    assert repr(frame) == (f"Frame(160x90, renderer='softraster numpy', 1 draw, {int(frame.covered.sum()):,} covered pixels, "
                           "tolerance for 8 sub-pixel bits)")


def test_triangle_count_counts_every_draw_of_a_mesh():
    cylinder = sr.make_cylinder(16)
    scene = sr.Scene(draws=[sr.Draw(MESH), sr.Draw(cylinder), sr.Draw(cylinder)])
    assert scene.triangle_count == 1 + 2 * cylinder.triangle_count
    assert sr.Scene(draws=[]).triangle_count == 0
