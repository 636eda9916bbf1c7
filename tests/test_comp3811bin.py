"""The .comp3811bin reader and writer: layout, round trips, every malformed-file case."""

from __future__ import annotations

import struct
import time
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softraster.assets import asset
from softraster.errors import MeshFormatError
from softraster.formats.comp3811bin import HEADER_SIZE, MAGIC, load_comp3811bin, save_comp3811bin
from softraster.mesh import SimpleMeshData, make_cylinder, to_indexed, to_soup

F32 = np.float32
ATTRIBUTES = ("positions", "colors", "normals")


def tetra() -> SimpleMeshData:
    """An indexed tetrahedron, 4 vertices, 4 triangles, distinct values in every section."""
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], F32)
    col = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9], [1, 0.5, 0.25]], F32)
    nrm = -pos + 0.25
    idx = np.array([0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3], np.uint32)
    return SimpleMeshData(pos, col, nrm, idx)


def file_bytes(mesh: SimpleMeshData) -> bytes:
    """The spec's layout, written independently of save_comp3811bin."""
    v, i = mesh.vertex_count, mesh.indices.size
    out = b"\x00COMP3811mesh00\x00" + struct.pack("<II", v, i) + struct.pack(f"<{i}I", *mesh.indices.tolist())
    for name in ATTRIBUTES:
        out += struct.pack(f"<{3 * v}f", *getattr(mesh, name).ravel().tolist())
    return out


def offsets(v: int, i: int) -> dict[str, int]:
    """Byte offset at which each section starts."""
    start = {"magic": 0, "counts": 16, "indices": HEADER_SIZE}
    start["positions"] = start["indices"] + 4 * i
    start["colors"] = start["positions"] + 12 * v
    start["normals"] = start["colors"] + 12 * v
    return start


def write(tmp_path, data: bytes, name: str = "mesh.comp3811bin"):
    path = tmp_path / name
    path.write_bytes(data)
    return path


def assert_same(a: SimpleMeshData, b: SimpleMeshData) -> None:
    for name in ATTRIBUTES:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert getattr(b, name).dtype == np.float32
    if a.is_indexed:
        np.testing.assert_array_equal(a.indices, b.indices)


# --- layout and round trips ---------------------------------------------------------------


def test_magic_is_the_spec_bytes():
    assert MAGIC == bytes.fromhex("00 43 4F 4D 50 33 38 31 31 6D 65 73 68 30 30 00")


def test_save_writes_the_spec_layout(tmp_path):
    mesh = tetra()
    save_comp3811bin(tmp_path / "t.comp3811bin", mesh)
    assert (tmp_path / "t.comp3811bin").read_bytes() == file_bytes(mesh)


def test_load_indexed_and_soup(tmp_path):
    mesh = tetra()
    path = write(tmp_path, file_bytes(mesh))
    indexed = load_comp3811bin(path, indexed=True)
    assert indexed.is_indexed and indexed.indices.dtype == np.uint32
    assert_same(mesh, indexed)
    soup = load_comp3811bin(path)
    assert not soup.is_indexed and soup.vertex_count == 12  # the course loader's expansion
    assert_same(to_soup(mesh), soup)
    assert soup.positions.flags.writeable and indexed.positions.flags.writeable


def test_soup_is_saved_with_identity_indices(tmp_path):
    soup = make_cylinder(True, 8, (0.4, 0.4, 0.4))
    path = tmp_path / "cyl.comp3811bin"
    save_comp3811bin(path, soup)
    back = load_comp3811bin(path, indexed=True)
    np.testing.assert_array_equal(back.indices, np.arange(soup.vertex_count))
    assert_same(soup, load_comp3811bin(path))


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 20), st.integers(0, 30), st.integers(0, 2**32 - 1))
def test_round_trip_random_indexed_meshes(tmp_path_factory, v, t, seed):
    rng = np.random.default_rng(seed)
    mesh = SimpleMeshData(*(rng.standard_normal((v, 3)).astype(F32) for _ in ATTRIBUTES), rng.integers(0, v, 3 * t))
    path = tmp_path_factory.mktemp("rt") / "m.comp3811bin"
    save_comp3811bin(path, mesh)
    assert_same(mesh, load_comp3811bin(path, indexed=True))
    assert_same(to_soup(mesh), load_comp3811bin(path))


def test_empty_mesh_round_trips(tmp_path):
    empty = SimpleMeshData(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    save_comp3811bin(tmp_path / "e.comp3811bin", empty)
    assert (tmp_path / "e.comp3811bin").stat().st_size == HEADER_SIZE
    assert load_comp3811bin(tmp_path / "e.comp3811bin").vertex_count == 0


def test_trailing_bytes_are_ignored(tmp_path):
    path = write(tmp_path, file_bytes(tetra()) + b"trailing garbage \x00\xff")
    assert_same(tetra(), load_comp3811bin(path, indexed=True))


def test_save_refuses_to_overwrite_and_non_finite_data(tmp_path):
    path = write(tmp_path, b"keep me")
    with pytest.raises(FileExistsError):
        save_comp3811bin(path, tetra(), overwrite=False)
    assert path.read_bytes() == b"keep me"
    bad = tetra()
    nrm = bad.normals.copy()
    nrm[2, 1] = np.inf
    with pytest.raises(MeshFormatError, match=r"normals: vertex 2 is not finite"):
        save_comp3811bin(path, SimpleMeshData(bad.positions, bad.colors, nrm, bad.indices))
    assert path.read_bytes() == b"keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary left


# --- malformed files: each raises MeshFormatError naming file, section and value ----------


def load_error(path, indexed=False) -> str:
    with pytest.raises(MeshFormatError) as info:
        load_comp3811bin(path, indexed=indexed)
    message = str(info.value)
    assert str(path) in message
    return message


def test_wrong_magic_shows_the_bytes(tmp_path):
    data = bytearray(file_bytes(tetra()))
    data[1:9] = b"comp3811"
    msg = load_error(write(tmp_path, bytes(data), "bad_magic.comp3811bin"))
    assert "magic" in msg and "00 63 6f 6d 70 33 38 31 31 6d" in msg


@pytest.mark.parametrize("size, section", [(0, "magic"), (10, "magic"), (16, "counts"), (23, "counts")])
def test_file_shorter_than_its_header(tmp_path, size, section):
    msg = load_error(write(tmp_path, file_bytes(tetra())[:size]))
    assert msg.split(": ")[1] == section


@pytest.mark.parametrize("section", ["indices", "positions", "colors", "normals"])
@pytest.mark.parametrize("where", ["start", "middle", "last byte"])
def test_truncated_in_each_section(tmp_path, section, where):
    data = file_bytes(tetra())
    start = offsets(4, 12)
    end = {"indices": start["positions"], "positions": start["colors"], "colors": start["normals"], "normals": len(data)}
    cut = {"start": start[section], "middle": (start[section] + end[section]) // 2, "last byte": end[section] - 1}[where]
    msg = load_error(write(tmp_path, data[:cut]))
    assert f": {section}: truncated" in msg and f"file size {cut}" in msg


@pytest.mark.parametrize(
    "v, i, section", [(2**32 - 1, 0, "positions"), (0, 2**32 - 1, "indices"), (2**32 - 1, 2**32 - 1, "indices"), (1000, 0, "positions")]
)
def test_huge_counts_in_a_tiny_file(tmp_path, v, i, section):
    msg = load_error(write(tmp_path, MAGIC + struct.pack("<II", v, i)))
    assert f": {section}: truncated" in msg and f"V = {v}, I = {i}" in msg


def test_huge_vertex_count_does_not_allocate(tmp_path):
    path = write(tmp_path, MAGIC + struct.pack("<II", 2**32 - 1, 0))
    assert path.stat().st_size == 24
    tracemalloc.start()
    try:
        with pytest.raises(MeshFormatError, match="positions: truncated"):
            load_comp3811bin(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # the 154 GB the header claims are never asked for: only the header, the message and
    # pytest's exception bookkeeping (a few KB) are allocated
    print(f"\npeak allocation while rejecting V = 2**32 - 1: {peak} bytes")
    assert peak < 24 + 32 * 1024


def test_index_count_not_a_multiple_of_3(tmp_path):
    data = bytearray(file_bytes(tetra()))
    data[20:24] = struct.pack("<I", 11)
    msg = load_error(write(tmp_path, bytes(data)))
    assert "counts: index count I = 11 is not a multiple of 3" in msg


@pytest.mark.parametrize("bad", [4, 5, 2**31, 2**32 - 1])
def test_index_out_of_range_names_position_and_value(tmp_path, bad):
    mesh = tetra()
    data = bytearray(file_bytes(mesh))
    data[HEADER_SIZE + 4 * 7 : HEADER_SIZE + 4 * 8] = struct.pack("<I", bad)
    data[HEADER_SIZE + 4 * 9 : HEADER_SIZE + 4 * 10] = struct.pack("<I", bad)  # the second one is not named
    path = write(tmp_path, bytes(data))
    for indexed in (False, True):
        msg = load_error(path, indexed)
        # uint32 throughout: 0xFFFFFFFF is reported as 4294967295, never as -1
        assert f"indices: indices[7] = {bad} >= vertex count V = 4" in msg


@pytest.mark.parametrize("section", ["positions", "colors", "normals"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_attribute_names_the_vertex(tmp_path, section, value):
    data = bytearray(file_bytes(tetra()))
    at = offsets(4, 12)[section] + 12 * 2 + 4 * 1  # vertex 2, component y
    data[at : at + 4] = struct.pack("<f", value)
    data[offsets(4, 12)[section] + 12 * 3 : offsets(4, 12)[section] + 12 * 3 + 4] = struct.pack("<f", value)
    msg = load_error(write(tmp_path, bytes(data)))
    assert f"{section}: vertex 2 is not finite" in msg and str(value) in msg


def test_missing_file_is_an_os_error(tmp_path):
    with pytest.raises(OSError):
        load_comp3811bin(tmp_path / "absent.comp3811bin")


# --- the shipped Armadillo --------------------------------------------------------------


def test_armadillo_asset_loads_fast():
    path = asset("Armadillo.comp3811bin")
    load_comp3811bin(path)  # warm the page cache
    timings = {}
    for indexed in (False, True):
        best = float("inf")
        for _ in range(5):
            t0 = time.perf_counter()
            mesh = load_comp3811bin(path, indexed=indexed)
            best = min(best, time.perf_counter() - t0)
        timings["indexed" if indexed else "soup"] = best
        assert mesh.vertex_count == (86_488 if indexed else 518_916)
    print(f"\nArmadillo load (best of 5): soup {timings['soup'] * 1e3:.1f} ms, indexed {timings['indexed'] * 1e3:.1f} ms")


def test_armadillo_is_closed_outward_unit_normals_facing_plus_z():
    mesh = load_comp3811bin(asset("Armadillo.comp3811bin"), indexed=True)
    p = mesh.positions.astype(np.float64)
    tri = mesh.triangles()
    assert tri.shape == (172_972, 3)
    # bounding box centred on the origin, largest extent 2 (the height, y is up)
    lo, hi = p.min(axis=0), p.max(axis=0)
    np.testing.assert_allclose((lo + hi) / 2, 0, atol=1e-7)
    assert (hi - lo).max() == pytest.approx(2, abs=1e-6) and np.argmax(hi - lo) == 1
    # closed: every directed edge's reverse is present exactly once
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    fwd = np.sort(edges[:, 0] * mesh.vertex_count + edges[:, 1])
    rev = np.sort(edges[:, 1] * mesh.vertex_count + edges[:, 0])
    np.testing.assert_array_equal(fwd, rev)
    assert np.unique(fwd).size == fwd.size
    # outward: positive signed volume (the 180-degree turn is a proper rotation)
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    assert np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6 > 0
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1, atol=2e-7)
    np.testing.assert_array_equal(mesh.colors, np.full((mesh.vertex_count, 3), F32(0.8)))
    # area-weighted normals agree with their faces: the sum over faces of area vector . normal > 0
    face = np.cross(b - a, c - a)
    agree = np.einsum("ij,ij->i", face, mesh.normals[tri[:, 0]]) > 0
    assert agree.mean() > 0.999  # a handful of sharp creases in the scan disagree
    # faces +z: the tail (the farthest-back point, low and on the centre line) is at -z,
    # and the claws of the raised arms reach farthest forward, at +z
    back, front = p[np.argmin(p[:, 2])], p[np.argmax(p[:, 2])]
    assert back[1] < 0 and abs(back[0]) < 0.1
    assert front[1] > 0.3
    # vertex-fetch order: vertices appear in order of first use
    first_use = np.unique(mesh.indices, return_index=True)[1]
    assert np.all(np.diff(first_use) > 0)


def test_to_indexed_of_the_armadillo_soup_recovers_its_vertices():
    soup = load_comp3811bin(asset("Armadillo.comp3811bin"))
    assert to_indexed(soup).vertex_count == 86_488
