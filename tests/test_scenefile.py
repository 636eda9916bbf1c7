"""softraster.scenefile: TOML scene files give the Scene they describe, and say where they are wrong."""

from __future__ import annotations

import struct
import textwrap
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from softraster import vmlib
from softraster.errors import SceneError
from softraster.figures import figure_cylinder, figure_scene, roll_transforms
from softraster.mesh import make_cylinder, to_indexed
from softraster.render import render
from softraster.scene import DirectionalLight, OrbitCamera
from softraster.scenefile import load_scene_file, parse_scene

REPO = Path(__file__).resolve().parents[1]
R = np.radians


def write(folder: Path, text: str, name: str = "scene.toml") -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text).lstrip("\n"), encoding="utf-8")
    return path


def write_comp3811bin(path: Path, positions, indices, color=(0.5, 0.5, 0.5)) -> None:
    """A .comp3811bin by hand, from docs/SCENES.md (not with the project's writer)."""
    pos = np.asarray(positions, np.float32)
    idx = np.asarray(indices, np.uint32)
    normals = np.tile(np.array([0, 0, 1], np.float32), (len(pos), 1))
    colors = np.tile(np.asarray(color, np.float32), (len(pos), 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(
        b"\x00COMP3811mesh00\x00" + struct.pack("<II", len(pos), len(idx)) + idx.tobytes()
        + pos.tobytes() + colors.tobytes() + normals.tobytes()
    )  # fmt: skip


QUAD = ([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], [0, 1, 2, 0, 2, 3])

FULL = """
[scene]
width = 200
height = 100
clear_color = [0.1, 0.2, 0.3]
depth_test = false
cull_back_faces = false
srgb = false

[camera]
phi = 0.25
theta_degrees = 30
radius = 7.5

[projection]
fov_y_degrees = 45
near = 0.5
far = 50

[light]
direction = [0, 2, 0]
diffuse = [1, 0.5, 0.25]
ambient = 0.1

[[mesh]]
name = "cyl"
cylinder = { capped = false, subdivs = 12, color = [0.4, 0.5, 0.6], pre_transform = [
    { scale = [8, 2, 2] }, { rotate_z = 90 } ] }
indexed = false

[[mesh]]
name = "quad"
path = "meshes/quad.comp3811bin"

[[draw]]
mesh = "cyl"
transform = [{ rotate_y = 30 }, { scale = [1, 2, 3] }, { translate = [2, 1, 0] }]

[[draw]]
mesh = "quad"
shading = "normals"
transform = [[1, 0, 0, 5], [0, 1, 0, 6], [0, 0, 1, 7], [0, 0, 0, 1]]

[[draw]]
mesh = "cyl"
"""


@pytest.fixture
def full_scene(tmp_path):
    write_comp3811bin(tmp_path / "meshes" / "quad.comp3811bin", *QUAD)
    return load_scene_file(write(tmp_path, FULL))


def test_a_full_file_gives_the_scene_it_describes(full_scene):
    s = full_scene
    assert (s.width, s.height) == (200, 100)
    assert_array_equal(s.clear_color, np.float32([0.1, 0.2, 0.3]))
    assert (s.depth_test, s.cull_back_faces, s.srgb) == (False, False, False)
    assert s.camera == OrbitCamera(0.25, float(R(30.0)), 7.5)
    assert_array_equal(s.projection, vmlib.make_perspective_projection(R(45.0), 200 / 100, 0.5, 50.0))
    want_light = DirectionalLight((0, 2, 0), (1, 0.5, 0.25), (0.1, 0.1, 0.1))
    assert_array_equal(s.light.direction, [0, 1, 0])
    for name in ("direction", "diffuse", "ambient"):
        assert_array_equal(getattr(s.light, name), getattr(want_light, name))
    assert len(s.draws) == 3 and [d.shading for d in s.draws] == ["lit", "normals", "lit"]
    assert s.draws[0].mesh is s.draws[2].mesh  # one mesh, loaded once, drawn twice


def test_transform_steps_apply_in_list_order(full_scene):
    # [A, B, C] -> C @ B @ A, multiplied left to right as written
    want = vmlib.make_translation((2, 1, 0)) @ vmlib.make_scaling(1, 2, 3) @ vmlib.make_rotation_y(R(30.0))
    got = full_scene.draws[0].model2world
    assert got.dtype == np.float32
    assert_array_equal(got, want)
    assert_array_equal(full_scene.draws[1].model2world, vmlib.make_translation((5, 6, 7)))
    assert_array_equal(full_scene.draws[2].model2world, vmlib.identity())
    # the order matters: the rotation is not applied last
    assert not np.array_equal(got, vmlib.make_rotation_y(R(30.0)) @ vmlib.make_translation((2, 1, 0)) @ vmlib.make_scaling(1, 2, 3))


def test_cylinder_is_make_cylinder_with_the_given_arguments(full_scene):
    pre = vmlib.make_rotation_z(R(90.0)) @ vmlib.make_scaling(8, 2, 2)
    want = make_cylinder(False, 12, (0.4, 0.5, 0.6), pre)
    got = full_scene.draws[0].mesh
    assert not got.is_indexed  # indexed = false
    for name in ("positions", "colors", "normals"):
        assert_array_equal(getattr(got, name), getattr(want, name))


def test_mesh_paths_are_relative_to_the_scene_file(full_scene, tmp_path, monkeypatch):
    quad = full_scene.draws[1].mesh
    assert quad.is_indexed  # the default
    assert_array_equal(quad.positions, np.float32(QUAD[0]))
    assert_array_equal(quad.indices, QUAD[1])
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the working directory plays no part
    again = load_scene_file(Path("..") / "scene.toml")
    assert_array_equal(again.draws[1].mesh.positions, quad.positions)


def test_defaults_are_the_exercise_setup(tmp_path):
    s = load_scene_file(write(tmp_path, '[[mesh]]\nname = "c"\ncylinder = {}\n[[draw]]\nmesh = "c"\n'))
    assert (s.width, s.height, s.depth_test, s.cull_back_faces, s.srgb) == (1280, 720, True, True, True)
    assert s.camera == OrbitCamera() and s.projection is None
    assert_array_equal(s.light.direction, DirectionalLight().direction)
    want = to_indexed(make_cylinder())  # course defaults True, 16, white, identity; indexed
    assert_array_equal(s.draws[0].mesh.positions, want.positions)
    assert_array_equal(s.draws[0].mesh.indices, want.indices)
    assert_array_equal(s.draws[0].model2world, vmlib.identity()) and s.draws[0].shading == "lit"


def test_matrix_forms_of_camera_and_projection():
    cam = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -4], [0, 0, 0, 1]]
    proj = vmlib.make_perspective_projection(1.0, 2.0, 0.1, 10.0).tolist()
    s = parse_scene(f"[camera]\nmatrix = {cam}\n[projection]\nmatrix = {proj}\n")
    assert_array_equal(s.world2camera, np.float32(cam))
    assert_array_equal(s.projection, np.float32(proj))


def test_size_override_keeps_the_projection_undistorted(tmp_path):
    path = write(tmp_path, "[scene]\nwidth = 100\nheight = 100\n[projection]\nfov_y_degrees = 50\n")
    s = load_scene_file(path, width=300, height=150)
    assert (s.width, s.height) == (300, 150)
    assert_array_equal(s.projection, vmlib.make_perspective_projection(R(50.0), 2.0, 0.1, 100.0))


def test_mode_overrides_indexed(tmp_path):
    path = write(tmp_path, '[[mesh]]\nname = "c"\ncylinder = {}\nindexed = true\n[[draw]]\nmesh = "c"\n')
    assert not load_scene_file(path, mode="soup").draws[0].mesh.is_indexed
    assert load_scene_file(path, mode="indexed").draws[0].mesh.is_indexed


def test_a_file_can_reproduce_figure_2_top_exactly(tmp_path):
    path = write(tmp_path, """
        [camera]
        theta_degrees = 60
        radius = 20
        [[mesh]]
        name = "cylinder"
        cylinder = { subdivs = 128, color = [0.4, 0.4, 0.4], pre_transform = [{ scale = [8, 2, 2] }, { rotate_z = 90 }] }
        [[draw]]
        mesh = "cylinder"
        """)
    s = load_scene_file(path, width=160, height=90)
    assert_array_equal(s.draws[0].mesh.positions, to_indexed(figure_cylinder()).positions)
    got, want = render(s), render(figure_scene("fig2-top", width=160, height=90))
    assert_array_equal(got.color, want.color)
    assert_array_equal(got.depth, want.depth)


def test_grid_and_assets_reproduce_figure_4():
    s = load_scene_file(REPO / "scenes" / "armadillo-roll.toml")
    fig = figure_scene("fig4-roll")
    assert len(s.draws) == 400
    for got, want in zip(s.draws, roll_transforms()):
        assert_array_equal(got.model2world, want)
    assert_array_equal(s.world2camera, fig.world2camera)
    assert s.draws[0].mesh.triangle_count == fig.draws[0].mesh.triangle_count
    assert_array_equal(s.draws[0].mesh.indices, fig.draws[0].mesh.indices)


def test_grid_offsets_come_after_the_transform():
    s = parse_scene('[[mesh]]\nname = "c"\ncylinder = {}\n[[draw]]\nmesh = "c"\ntransform = [{ scale = 2 }]\n'
                    'grid = { count = [2, 3, 1], spacing = [1, 10, 0] }\n')  # fmt: skip
    offsets = [(x, y, 0.0) for y in (-10.0, 0.0, 10.0) for x in (-0.5, 0.5)]  # y outer, x fastest
    assert len(s.draws) == 6
    for d, off in zip(s.draws, offsets):
        assert_array_equal(d.model2world, vmlib.make_translation(off) @ vmlib.make_scaling(2, 2, 2))


def test_the_example_scene_files_load():
    for path in sorted((REPO / "scenes").glob("*.toml")):
        draws = len(load_scene_file(path).draws)
        assert draws == 0 if path.name == "empty.toml" else draws >= 1, path  # empty.toml: a frame's fixed cost


def test_ply_meshes(tmp_path):
    write(tmp_path, """
        ply
        format ascii 1.0
        element vertex 4
        property float x
        property float y
        property float z
        element face 1
        property list uchar int vertex_indices
        end_header
        0 0 0
        4 0 0
        4 2 0
        0 2 0
        4 0 1 2 3
        """, "meshes/square.ply")  # fmt: skip
    s = parse_scene("""
        [[mesh]]
        name = "sq"
        path = "meshes/square.ply"
        center = true
        scale_to = 2
        color = [1, 0, 0]
        [[mesh]]
        name = "soup"
        path = "meshes/square.ply"
        indexed = false
        [[draw]]
        mesh = "sq"
        [[draw]]
        mesh = "soup"
        """.replace("\n        ", "\n"), tmp_path, "s.toml")  # fmt: skip
    sq, soup = s.draws[0].mesh, s.draws[1].mesh
    assert sq.is_indexed and sq.triangle_count == 2  # the quad as a fan of two triangles
    assert_array_equal(sq.positions, np.float32([[-1, -0.5, 0], [1, -0.5, 0], [1, 0.5, 0], [-1, 0.5, 0]]))
    assert_array_equal(sq.colors, np.tile(np.float32([1, 0, 0]), (4, 1)))
    assert_array_equal(sq.normals, np.tile(np.float32([0, 0, 1]), (4, 1)))  # area normals, CCW in xy
    assert not soup.is_indexed and soup.vertex_count == 6
    assert_array_equal(soup.colors, np.ones((6, 3), np.float32))  # the file has none: white


# ---- errors: each names the file, the line, the table and the key ------------------------

MESH = '[[mesh]]\nname = "cyl"\ncylinder = { subdivs = 8 }\n'

ERRORS = [
    # (file text, line, message start after "file:line: ")
    (MESH + '[[draw]]\nmesh = "cyl"\n[[draw]]\nmesh = "cyl"\nshadng = "lit"\n', 8,
     "[[draw]] #2: unknown key 'shadng' (did you mean 'shading'?)"),
    (MESH + '[[draw]]\nmesh = "cyl"\nshading = "lt"\n', 6,
     "[[draw]] #1: shading: expected one of 'lit', 'normals', got 'lt' (did you mean 'lit'?)"),
    (MESH + '[[draw]]\nmesh = "cly"\n', 5, "[[draw]] #1: mesh: unknown mesh 'cly' (did you mean 'cyl'?)"),
    (MESH + '[[draw]]\nmesh = "cyl"\ntransform = [\n  { rotate_y = 30 },\n  { scal = 2 },\n]\n', 8,
     "[[draw]] #1: transform[1]: unknown key 'scal' (did you mean 'scale'?)"),
    (MESH + '[[draw]]\nmesh = "cyl"\ntransform = [{ translate = [1, 2] }]\n', 6,
     "[[draw]] #1: transform[0].translate: expected 3 finite numbers [x, y, z], got [1, 2] (an array)"),
    (MESH + '[[draw]]\nmesh = "cyl"\ntransform = [{ scale = 0 }]\n', 6, "[[draw]] #1: transform: the transform has no normal matrix"),
    ('[scene]\nwidth = "640"\n', 2, "[scene]: width: expected an integer in 1..16384, got '640' (a string)"),
    ('[scene]\n\nheight = 720\ndepth_test = 1\n', 4, "[scene]: depth_test: expected true or false, got 1 (an integer)"),
    ('[camera]\nphi = 0\nmatrix = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n', 2,
     "[camera]: phi: a camera given as 'matrix' (world2camera) takes no orbit keys"),
    ('[camera]\nmatrix = [[1, 0], [0, 1]]\n', 2, "[camera]: matrix: expected a 4 x 4 matrix"),
    ('[projection]\nnear = 5\nfar = 1\n', 3, "[projection]: far: need 0 < near < far, got near = 5, far = 1"),
    ('[light]\ndirection = [0, 0, 0]\n', 2, "[light]: direction: the light direction must not be [0, 0, 0]"),
    ('[[mesh]]\nname = "c"\n\n[mesh.cylinder]\nsubdivs = 2\n', 5,
     "[[mesh]] #1 'c': cylinder.subdivs: expected an integer in 3..65536, got 2 (an integer)"),
    ('[[mesh]]\nname = "c"\ncylinder = { caped = true }\n', 3, "[[mesh]] #1 'c': cylinder: unknown key 'caped' (did you mean 'capped'?)"),
    ('[[mesh]]\nname = "c"\n', 1, "[[mesh]] #1 'c': a [[mesh]] needs one of 'path', 'asset' or 'cylinder'"),
    ('[[mesh]]\ncylinder = {}\n', 1, "[[mesh]] #1: missing key 'name'"),
    ('[[mesh]]\nname = "c"\ncylinder = {}\npath = "a.ply"\n', 4, "[[mesh]] #1 'c': path: give one of 'path', 'asset' or 'cylinder', not cylinder and path"),
    ('[[mesh]]\nname = "a"\nasset = "Armadillo.comp3811bin"\nscale_to = 2\n', 4,
     "[[mesh]] #1 'a': scale_to: 'scale_to' applies only to .ply meshes"),
    ('[[mesh]]\nname = "m"\npath = "mesh.obj"\n', 3, "[[mesh]] #1 'm': path: unknown mesh format '.obj'"),
    ('width = 640\n', 1, "top level: unknown key 'width' (it belongs in a [scene] table)"),
    ('[camra]\nphi = 1\n', 1, "top level: unknown key 'camra' (did you mean 'camera'?)"),
    ('[mesh]\nname = "c"\n', 1, "top level: mesh: write [[mesh]] (an array of tables, one per mesh), not [mesh]"),
]


@pytest.mark.parametrize("text, line, message", ERRORS, ids=[e[2][:40] for e in ERRORS])
def test_errors_name_the_line_and_key(tmp_path, text, line, message):
    path = write(tmp_path, text)
    with pytest.raises(SceneError) as info:
        load_scene_file(path)
    assert str(info.value).startswith(f"{path}:{line}: {message}"), str(info.value)


def test_a_missing_mesh_file_is_named_with_its_resolved_path(tmp_path):
    path = write(tmp_path, '[scene]\nwidth = 64\n\n[[mesh]]\nname = "bunny"\npath = "meshes/bunny.ply"\n', "sub/scene.toml")
    with pytest.raises(SceneError) as info:
        load_scene_file(path)
    assert str(info.value) == f"{path}:6: [[mesh]] #1 'bunny': path: file not found: {tmp_path / 'sub' / 'meshes' / 'bunny.ply'}"


def test_a_malformed_mesh_file_is_reported_at_its_key(tmp_path):
    (tmp_path / "bad.comp3811bin").write_bytes(b"not a mesh at all")
    path = write(tmp_path, '[[mesh]]\nname = "b"\npath = "bad.comp3811bin"\n')
    with pytest.raises(SceneError, match=r":3: \[\[mesh\]\] #1 'b': path: cannot load .*bad\.comp3811bin.*magic"):
        load_scene_file(path)


def test_invalid_toml_keeps_tomllib_position(tmp_path):
    path = write(tmp_path, "[scene]\nwidth = 16O\n")
    with pytest.raises(SceneError, match=r"^.*scene\.toml:2:\d+: invalid TOML: "):
        load_scene_file(path)


def test_a_missing_scene_file_is_an_os_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="scene file not found"):
        load_scene_file(tmp_path / "nope.toml")


def test_a_size_override_out_of_range_is_a_scene_error(tmp_path):
    with pytest.raises(SceneError, match="width"):
        load_scene_file(write(tmp_path, ""), width=100_000)


def test_the_docstring_example_is_a_valid_scene():
    import softraster.scenefile as sf

    doc = sf.__doc__
    block = doc.split("A complete example (every key, most at their default)::\n", 1)[1].split("\nThe rules", 1)[0]
    text = textwrap.dedent(block)
    assert "[[draw]]" in text and "bunny.ply" in text
    # the example's PLY path is ../data/bunny.ply: the repository's bunny, seen from scenes/
    base = Path(__file__).resolve().parents[1] / "scenes"
    s = parse_scene(text, base, "example.toml")
    assert len(s.draws) == 1 + 3 * 1 * 2  # the cylinder, then the armadillo's 3 x 1 x 2 grid
    assert [d.shading for d in s.draws] == ["lit"] + ["normals"] * 6
    assert s.camera == OrbitCamera(0.0, 0.2, 3.0)
