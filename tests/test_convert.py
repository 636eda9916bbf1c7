"""``softraster convert``: PLY reading, the transform steps, normals, reordering, the CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import plyfile
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softraster.cli import main
from softraster.errors import MeshFormatError
from softraster.formats.comp3811bin import load_comp3811bin
from softraster.formats.convert import ConvertOptions, acmr, convert_mesh, optimize, rotation_xyz
from softraster.formats.ply import PlyMesh, read_ply

REPO = Path(__file__).parents[1]
DATA = REPO / "data"  # the source PLYs, with data/SOURCES.md

# a regular octahedron of radius 2 around (5, -3, 2), faces counter-clockwise from outside
OCTA_CENTRE = np.array([5.0, -3.0, 2.0])
OCTA_DIRS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
OCTA_FACES = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]

# a 2 x 4 x 6 box with corner (10, 20, 30), as 6 outward quads
BOX_LO, BOX_SIZE = np.array([10.0, 20.0, 30.0]), np.array([2.0, 4.0, 6.0])
BOX_CORNERS = BOX_LO + BOX_SIZE * np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
BOX_QUADS = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]


def write_ply(path, positions, faces, normals=None, colors=None, text=False, face_prop="vertex_indices", extra_vertices=0):
    """A PLY with float vertices, optional nx/ny/nz and uchar colours, faces as int lists."""
    positions = np.concatenate([positions, np.full((extra_vertices, 3), 7.0)])
    fields = [("x", "f4"), ("y", "f4"), ("z", "f4")]
    if normals is not None:
        normals = np.concatenate([normals, np.ones((extra_vertices, 3))])
        fields += [("nx", "f4"), ("ny", "f4"), ("nz", "f4")]
    if colors is not None:
        colors = np.concatenate([colors, np.zeros((extra_vertices, 3), int)])
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertex = np.empty(len(positions), dtype=fields)
    for k, name in enumerate("xyz"):
        vertex[name] = positions[:, k]
        if normals is not None:
            vertex["n" + name] = normals[:, k]
    if colors is not None:
        for k, name in enumerate(("red", "green", "blue")):
            vertex[name] = colors[:, k]
    face = np.empty(len(faces), dtype=[(face_prop, object)])
    face[face_prop] = [np.asarray(f, np.int32) for f in faces]
    plyfile.PlyData(
        [plyfile.PlyElement.describe(vertex, "vertex"), plyfile.PlyElement.describe(face, "face")], text=text
    ).write(str(path))
    return path


@pytest.fixture
def octa(tmp_path):
    return write_ply(tmp_path / "octa.ply", OCTA_CENTRE + 2 * OCTA_DIRS, OCTA_FACES)


@pytest.fixture
def box(tmp_path):
    return write_ply(tmp_path / "box.ply", BOX_CORNERS, BOX_QUADS)


def convert(*args) -> int:
    return main(["convert", *map(str, args)])


def signed_volume(mesh) -> float:
    p = mesh.positions.astype(np.float64)
    t = mesh.triangles()
    return float(np.einsum("ij,ij->i", p[t[:, 0]], np.cross(p[t[:, 1]], p[t[:, 2]])).sum() / 6)


# --- PLY reading ------------------------------------------------------------------------


@pytest.mark.parametrize("text", [False, True])
@pytest.mark.parametrize("face_prop", ["vertex_indices", "vertex_index"])
def test_read_ply_fans_polygons(tmp_path, text, face_prop):
    pentagon = [0, 1, 2, 3, 4]
    pos = np.array([[np.cos(a), np.sin(a), 0] for a in np.linspace(0, 2 * np.pi, 5, endpoint=False)])
    path = write_ply(tmp_path / "p.ply", pos, [pentagon, [0, 1, 2]], text=text, face_prop=face_prop)
    ply = read_ply(path)
    np.testing.assert_array_equal(ply.triangles, [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 1, 2]])
    assert ply.triangles.dtype == np.int64
    np.testing.assert_array_equal(ply.positions, pos.astype(np.float32))
    assert ply.normals is None and ply.colors is None


def test_read_ply_normals_and_colours(tmp_path):
    cols = np.array([[255, 0, 51], [0, 255, 102], [10, 20, 30]] * 2)
    path = write_ply(tmp_path / "c.ply", OCTA_DIRS, OCTA_FACES, normals=OCTA_DIRS, colors=cols)
    ply = read_ply(path)
    np.testing.assert_array_equal(ply.normals, OCTA_DIRS)
    np.testing.assert_allclose(ply.colors, cols / 255, rtol=1e-15)


def malformed_plys(tmp_path) -> dict[str, tuple[Path, str]]:
    ok = write_ply(tmp_path / "ok.ply", OCTA_DIRS, OCTA_FACES).read_bytes()
    text_ok = write_ply(tmp_path / "ok_text.ply", OCTA_DIRS, OCTA_FACES, text=True).read_bytes()
    assert b"\n3 0 2 4" in text_ok and b"element face 8" in ok
    nan = OCTA_DIRS.copy()
    nan[3, 2] = np.nan
    cases = {
        "not a ply": (b"hello world\n", "not a readable PLY"),
        "empty": (b"", "not a readable PLY"),
        # 7 bytes short: the face rows cannot all be triangles, so refused from the header
        "truncated": (ok[: len(ok) - 7], "face': the header claims 8 rows, which need at least 104 bytes"),
        "truncated in a vertex": (ok[: len(ok) - 8 * 13 - 5], "vertex': the header claims 6 rows, which need at least 72 bytes"),
        "bad header": (ok.replace(b"element face", b"element fac3 x"), "header: 'element fac3 x 8': expected 'element NAME COUNT'"),
        # counts plyfile would take (a negative one killed the interpreter with SIGFPE)
        "negative count": (ok.replace(b"element face 8", b"element face -1"), "'element face -1': expected .* COUNT a whole number"),
        "non-digit count": (ok.replace(b"element face 8", b"element face 8.0"), "'element face 8.0': expected"),
        "unicode digit count": (ok.replace(b"element face 8", "element face \u0668".encode()), "expected 'element NAME COUNT'"),
        "absurd count": (ok.replace(b"element face 8", b"element face " + b"9" * 40), r"face': the header claims 9{40} rows"),
        # plyfile would allocate 4e9 rows (tens of GB) before noticing: checked against the size
        "huge face count": (ok.replace(b"element face 8", b"element face 4000000000"), "face': the header claims 4000000000 rows"),
        "huge vertex count": (ok.replace(b"element vertex 6", b"element vertex 4000000000"), "vertex': the header claims"),
        "ascii list length overflow": (text_ok.replace(b"\n3 0 2 4", b"\n300 0 2 4"), "not a readable PLY"),
    }
    out = {}
    for name, (data, match) in cases.items():
        p = tmp_path / f"{name.replace(' ', '_')}.ply"
        p.write_bytes(data)
        out[name] = (p, match)
    out["index out of range"] = (write_ply(tmp_path / "oor.ply", OCTA_DIRS, OCTA_FACES[:-1] + [[0, 3, 6]]), r"face 7: vertex_indices holds 6, outside \[0, 6\)")
    out["negative index"] = (write_ply(tmp_path / "neg.ply", OCTA_DIRS, [[0, -1, 2]] + OCTA_FACES), "face 0: vertex_indices holds -1")
    # a face too short for a polygon: named, where the file has the bytes of a triangle for it
    two = tmp_path / "two.ply"
    two.write_bytes(text_ok.replace(b"\n3 0 2 4", b"\n2 0 2   ", 1))
    out["two-vertex face"] = (two, "face 0: vertex_indices has 2 vertices")
    # ... and from the header, where it does not (binary: 13 bytes a triangle, 9 this face)
    out["two-vertex face, short file"] = (write_ply(tmp_path / "two_bin.ply", OCTA_DIRS, OCTA_FACES + [[0, 1]]),
                                          r"face': the header claims 9 rows, which need at least 117 bytes \(a face holds at least 3")
    out["nan vertex"] = (write_ply(tmp_path / "nan.ply", nan, OCTA_FACES), r"vertex 3: x, y, z not finite")
    no_face = plyfile.PlyData([plyfile.PlyElement.describe(np.zeros(3, [("x", "f4"), ("y", "f4"), ("z", "f4")]), "vertex")])
    no_face.write(str(tmp_path / "noface.ply"))
    out["no faces"] = (tmp_path / "noface.ply", "no element 'face'")
    no_z = plyfile.PlyData([plyfile.PlyElement.describe(np.zeros(3, [("x", "f4"), ("y", "f4")]), "vertex")])
    no_z.write(str(tmp_path / "noz.ply"))
    out["no z"] = (tmp_path / "noz.ply", "property z missing")
    return out


def test_read_ply_malformed(tmp_path):
    for name, (path, match) in malformed_plys(tmp_path).items():
        with pytest.raises(MeshFormatError, match=match) as info:
            read_ply(path)
        assert str(path) in str(info.value), name


def test_cli_malformed_ply_exits_2_and_writes_nothing(tmp_path, capsys):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    for name, (path, _) in malformed_plys(tmp_path).items():
        out = out_dir / "x.comp3811bin"
        assert convert(path, out) == 2, name
        assert "softraster convert: error:" in capsys.readouterr().err
        assert list(out_dir.iterdir()) == [], name  # no output, no temporary file


# --- the transform steps ----------------------------------------------------------------


def test_center_scale_normals_of_an_octahedron(tmp_path, octa, capsys):
    out = tmp_path / "o.comp3811bin"
    assert convert(octa, out, "--center", "--scale-to", 1) == 0
    printed = capsys.readouterr().out
    assert "6 vertices" in printed and "8 triangles" in printed and "24 soup vertices" in printed
    mesh = load_comp3811bin(out, indexed=True)
    # centred, radius 2 scaled to 0.5: exact in binary floating point
    np.testing.assert_array_equal(mesh.positions, 0.5 * OCTA_DIRS)
    # each vertex sits on 4 congruent faces: its area-weighted normal is its direction, exactly
    np.testing.assert_array_equal(mesh.normals, OCTA_DIRS)
    np.testing.assert_array_equal(mesh.colors, np.ones((6, 3)))  # the default colour
    np.testing.assert_array_equal(mesh.indices, np.ravel(OCTA_FACES))  # file order kept
    assert signed_volume(mesh) > 0


def test_steps_are_centre_then_scale_then_rotate(tmp_path, box):
    out = tmp_path / "b.comp3811bin"
    assert convert(box, out, "--center", "--scale-to", 3, "--rotate-y", 90, "--rotate-x", 90) == 0
    mesh = load_comp3811bin(out, indexed=True)
    centred_scaled = (BOX_CORNERS - (BOX_LO + BOX_SIZE / 2)) * 0.5  # largest extent 6 -> 3
    # Ry(90): (x, y, z) -> (z, y, -x), after Rx(90): (x, y, z) -> (x, -z, y)
    rx_then_ry = np.stack([centred_scaled[:, 1], -centred_scaled[:, 2], -centred_scaled[:, 0]], axis=1)
    np.testing.assert_array_equal(mesh.positions, rx_then_ry)
    assert mesh.triangle_count == 12  # 6 quads as fans
    np.testing.assert_array_equal(mesh.indices[:6], [0, 2, 3, 0, 3, 1])
    assert signed_volume(mesh) == pytest.approx(1 * 2 * 3)  # proper rotations keep it outward


def test_rotation_matrix_conventions():
    np.testing.assert_array_equal(rotation_xyz(0, 180, 0), np.diag([-1.0, 1, -1]))  # exact
    np.testing.assert_array_equal(rotation_xyz(90, 0, 0) @ [0, 1, 0], [0, 0, 1])  # y -> z, CCW
    np.testing.assert_array_equal(rotation_xyz(0, 0, -270) @ [1, 0, 0], [0, 1, 0])
    r = rotation_xyz(10, 20, 30)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)
    a = np.radians(30)
    np.testing.assert_allclose(rotation_xyz(0, 0, 30), [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def test_colour_and_file_normals(tmp_path):
    cols = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]] * 2)
    tilted = OCTA_DIRS + [0, 0, 0.5]  # not unit, not the area normals: must be used as given
    src = write_ply(tmp_path / "c.ply", OCTA_DIRS, OCTA_FACES, normals=tilted, colors=cols)
    assert convert(src, tmp_path / "file.comp3811bin", "--rotate-y", 180) == 0
    mesh = load_comp3811bin(tmp_path / "file.comp3811bin", indexed=True)
    np.testing.assert_array_equal(mesh.colors, cols / 255)  # the file's colours
    want = (tilted * [-1, 1, -1]) / np.linalg.norm(tilted, axis=1, keepdims=True)
    np.testing.assert_allclose(mesh.normals, want, rtol=0, atol=6e-8)  # float32 rounding
    assert convert(src, tmp_path / "area.comp3811bin", "--normals", "area", "--color", 0.25, 0.5, 1) == 0
    mesh = load_comp3811bin(tmp_path / "area.comp3811bin", indexed=True)
    np.testing.assert_array_equal(mesh.normals, OCTA_DIRS)
    np.testing.assert_array_equal(mesh.colors, np.tile([0.25, 0.5, 1], (6, 1)))


def test_unused_vertices_are_dropped(tmp_path, capsys):
    src = write_ply(tmp_path / "u.ply", OCTA_DIRS, OCTA_FACES, extra_vertices=2)
    assert convert(src, tmp_path / "u.comp3811bin") == 0
    assert "6 vertices (2 unused vertices dropped)" in capsys.readouterr().out
    assert load_comp3811bin(tmp_path / "u.comp3811bin", indexed=True).vertex_count == 6


def test_conversion_errors(tmp_path, octa):
    flat = PlyMesh(np.zeros((3, 3)), np.array([[0, 1, 2]]))
    with pytest.raises(MeshFormatError, match="zero extent"):
        convert_mesh(flat, ConvertOptions(scale_to=1))
    # a used vertex with no area around it has no normal: an error naming it, no invented one
    with pytest.raises(MeshFormatError, match=r"vertex 0: area-weighted normal is \[0.0, 0.0, 0.0\]"):
        convert_mesh(flat, ConvertOptions())
    with pytest.raises(MeshFormatError, match="has no nx, ny, nz"):
        convert_mesh(read_ply(octa), ConvertOptions(normals="file"))
    with pytest.raises(MeshFormatError, match="no triangles"):
        convert_mesh(PlyMesh(np.zeros((3, 3)), np.zeros((0, 3), np.int64)), ConvertOptions())
    for bad in (ConvertOptions(scale_to=0), ConvertOptions(scale_to=float("nan")), ConvertOptions(color=(1, 1)), ConvertOptions(normals="smooth")):
        with pytest.raises(ValueError):
            convert_mesh(read_ply(octa), bad)
    assert convert(octa, tmp_path / "x.comp3811bin", "--scale-to", -1) == 2
    assert convert(tmp_path / "missing.ply", tmp_path / "x.comp3811bin") == 2
    (tmp_path / "m.obj").write_text("v 0 0 0\n")
    assert convert(tmp_path / "m.obj", tmp_path / "x.comp3811bin") == 2
    assert not (tmp_path / "x.comp3811bin").exists()


def test_refuses_to_overwrite_without_force_exit_3(tmp_path, octa, capsys):
    out = tmp_path / "o.comp3811bin"
    out.write_bytes(b"precious")
    assert convert(octa, out) == 3
    assert capsys.readouterr().err == f"softraster convert: not written: {out} exists; pass --force to replace it (nothing was written)\n"
    assert out.read_bytes() == b"precious"
    assert convert(octa, out, "--force") == 0
    assert load_comp3811bin(out).vertex_count == 24
    assert convert(octa, out, "-f") == 0  # the short form, as in every subcommand


# --- reordering and the cache miss ratio --------------------------------------------------


def test_acmr_exact_values():
    assert acmr(np.array([0, 1, 2]), 16) == 3.0
    assert acmr(np.array([0, 1, 2, 2, 1, 3]), 16) == 2.0
    seq = np.array([0, 1, 2, 3, 4, 5, 0, 1, 2])
    assert acmr(seq, 3) == 3.0 and acmr(seq, 6) == 2.0
    # FIFO, not LRU: the hit on 0 does not refresh it, so 3 evicts it (LRU would give 2.0)
    assert acmr(np.array([0, 1, 2, 0, 3, 0]), 3) == 2.5
    assert acmr(np.array([], np.uint32), 16) == 0.0


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(0, 12), min_size=3, max_size=60).map(lambda x: x[: len(x) // 3 * 3]), st.integers(1, 8))
def test_acmr_matches_a_literal_fifo(indices, size):
    cache, misses = [], 0
    for v in indices:
        if v not in cache:
            misses += 1
            cache.append(v)
            if len(cache) > size:
                cache.pop(0)
    assert acmr(np.array(indices), size) == misses / (len(indices) // 3)


def grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """An n x n grid of quads as triangles, in a cache-hostile (shuffled) order."""
    ij = np.array([[i, j] for j in range(n + 1) for i in range(n + 1)], float)
    pos = np.concatenate([ij, np.zeros((len(ij), 1))], axis=1)
    v = lambda i, j: j * (n + 1) + i  # noqa: E731
    tri = [[v(i, j), v(i + 1, j), v(i + 1, j + 1)] for j in range(n) for i in range(n)]
    tri += [[v(i, j), v(i + 1, j + 1), v(i, j + 1)] for j in range(n) for i in range(n)]
    tri = np.array(tri)[np.random.default_rng(0).permutation(2 * n * n)]
    return pos, tri


def soup_triangles(positions, colors, normals, tri) -> list[tuple]:
    """Each triangle as its 3 corners (position, colour, normal), rotated to start at its
    smallest corner (a rotation keeps the winding), sorted: equal for the same triangles."""
    corners = np.concatenate([positions, colors, normals], axis=1)[tri]  # (T, 3, 9)
    out = []
    for c in map(lambda t: [tuple(r) for r in t], corners.tolist()):
        r = c.index(min(c))
        out.append(tuple(c[r:] + c[:r]))
    return sorted(out)


def test_optimize_keeps_the_triangles_and_lowers_acmr():
    pos, tri = grid(30)
    mesh, report = convert_mesh(PlyMesh(pos, tri), ConvertOptions(optimize=True))
    assert report.acmr_after[16] < 1.0 < 2.0 < report.acmr_before[16]
    assert report.acmr_after[32] < report.acmr_before[32]
    plain, _ = convert_mesh(PlyMesh(pos, tri), ConvertOptions(optimize=False))
    assert soup_triangles(mesh.positions, mesh.colors, mesh.normals, mesh.triangles()) == soup_triangles(
        plain.positions, plain.colors, plain.normals, plain.triangles()
    )
    first_use = np.unique(mesh.indices, return_index=True)[1]
    assert np.all(np.diff(first_use) > 0)  # vertex fetch order: vertices in order of first use


def test_optimize_moves_every_attribute_with_its_vertex():
    rng = np.random.default_rng(1)
    pos, tri = grid(6)
    attrs = [rng.standard_normal((len(pos), 3)).astype(np.float32) for _ in range(3)]
    idx, new = optimize(tri.reshape(-1).astype(np.uint32), attrs)
    assert idx.dtype == np.uint32 and idx.size == tri.size
    assert soup_triangles(*new, idx.reshape(-1, 3)) == soup_triangles(*attrs, tri)


# --- the Armadillo asset ------------------------------------------------------------------

ARMADILLO_RECIPE = ["--center", "--scale-to", "2", "--rotate-y", "180", "--normals", "area", "--color", "0.8", "0.8", "0.8", "--optimize"]


def test_armadillo_asset_rebuilds_to_the_same_bytes(tmp_path, capsys):
    out = tmp_path / "Armadillo.comp3811bin"
    assert convert(DATA / "armadillo.ply", out, *ARMADILLO_RECIPE) == 0
    printed = capsys.readouterr().out
    assert "86,488 vertices, 172,972 triangles, 518,916 soup vertices" in printed
    assert out.read_bytes() == (REPO / "assets" / "Armadillo.comp3811bin").read_bytes()
    # the turn is exact: the asset is the centred, scaled PLY with x and z negated
    ply = read_ply(DATA / "armadillo.ply")
    lo, hi = ply.positions.min(axis=0), ply.positions.max(axis=0)
    want = ((ply.positions - (lo + hi) / 2) * (2 / (hi - lo).max()) * [-1, 1, -1]).astype(np.float32)
    mesh = load_comp3811bin(out, indexed=True)
    assert sorted(map(tuple, mesh.positions)) == sorted(map(tuple, want))
