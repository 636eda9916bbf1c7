"""SimpleMeshData, make_cylinder, soup <-> indexed and concatenate (``docs/SCENES.md``)."""

from __future__ import annotations

import numpy as np
import pytest
from _affine import affine_matrices, cond3
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from softraster import vmlib
from softraster.errors import SingularMatrixError
from softraster.mesh import SimpleMeshData, concatenate, make_cylinder, to_indexed, to_soup

F32 = np.float32
EPS32 = float(np.finfo(np.float32).eps)
PROPS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])


def face_normals(mesh: SimpleMeshData) -> np.ndarray:
    """``(T, 3) float64`` geometric normals ``(b - a) x (c - a)`` of the soup's triangles."""
    p = mesh.positions.astype(np.float64).reshape(-1, 3, 3)
    return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])


def unit(a: np.ndarray) -> np.ndarray:
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def parts(mesh: SimpleMeshData, n: int) -> dict[str, slice]:
    """Vertex ranges of the shell and the two caps (the order make_cylinder writes them)."""
    return {"shell": slice(0, 6 * n), "cap0": slice(6 * n, 9 * n), "cap1": slice(9 * n, 12 * n)}


# --- make_cylinder ----------------------------------------------------------------------


@pytest.mark.parametrize("capped, n, want", [(True, 16, 192), (False, 16, 96), (True, 3, 36), (False, 128, 768)])
def test_cylinder_vertex_counts(capped, n, want):
    mesh = make_cylinder(capped, n)
    assert mesh.vertex_count == want and not mesh.is_indexed
    assert mesh.positions.dtype == mesh.normals.dtype == mesh.colors.dtype == np.float32


def test_cylinder_layout_matches_the_course():
    n = 4
    mesh = make_cylinder(True, n, (0.25, 0.5, 0.75))
    ang = np.arange(n + 1, dtype=F32) / F32(n) * F32(2 * np.pi)
    ang[0] = 0
    ring = lambda x, k: [x, np.cos(ang[k]), np.sin(ang[k])]  # noqa: E731
    # first shell segment: (0,prev) (0,cur) (1,prev) and (0,cur) (1,cur) (1,prev)
    np.testing.assert_array_equal(mesh.positions[:6], np.array([ring(0, 0), ring(0, 1), ring(1, 0), ring(0, 1), ring(1, 1), ring(1, 0)], F32))
    # first triangle of each cap: a fan from its centre
    np.testing.assert_array_equal(mesh.positions[6 * n : 6 * n + 3], np.array([[0, 0, 0], ring(0, 1), ring(0, 0)], F32))
    np.testing.assert_array_equal(mesh.positions[9 * n : 9 * n + 3], np.array([[1, 0, 0], ring(1, 0), ring(1, 1)], F32))
    np.testing.assert_array_equal(mesh.normals[6 * n : 9 * n], np.tile([-1, 0, 0], (3 * n, 1)))
    np.testing.assert_array_equal(mesh.normals[9 * n :], np.tile([1, 0, 0], (3 * n, 1)))
    # shell normals are (0, y, z) of the point, renormalised (1 ulp: cos^2 + sin^2 != 1 in float32)
    shell = slice(0, 6 * n)
    np.testing.assert_array_equal(mesh.normals[shell, 0], 0)
    np.testing.assert_allclose(mesh.normals[shell, 1:], mesh.positions[shell, 1:], rtol=0, atol=EPS32)
    np.testing.assert_array_equal(mesh.colors, np.tile(np.array([0.25, 0.5, 0.75], F32), (12 * n, 1)))


@pytest.mark.parametrize("capped", [True, False])
def test_cylinder_winding_is_counter_clockwise_from_outside(capped):
    n = 16
    mesh = make_cylinder(capped, n)
    g = face_normals(mesh)
    centroid = mesh.positions.astype(np.float64).reshape(-1, 3, 3).mean(axis=1)
    shell_t = 2 * n  # triangles
    outward = centroid[:shell_t] * [0, 1, 1]  # radial direction at the triangle
    assert np.all(np.einsum("ij,ij->i", g[:shell_t], outward) > 0)
    if capped:
        assert np.all(g[shell_t : 3 * n, 0] < 0) and np.all(g[3 * n :, 0] > 0)
        # a closed, outward mesh has positive signed volume: that of the prism over the n-gon
        p = mesh.positions.astype(np.float64).reshape(-1, 3, 3)
        volume = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6
        assert volume == pytest.approx(n / 2 * np.sin(2 * np.pi / n), rel=1e-6)


@PROPS
@given(affine_matrices(), st.integers(16, 64), st.booleans())
def test_cylinder_under_a_pre_transform(m, n, capped):
    mesh = make_cylinder(capped, n, (1, 1, 1), m)
    m64 = m.astype(np.float64)
    m3 = m64[:3, :3]
    tol = 16 * EPS32 * cond3(m)
    # positions are the transformed base cylinder (w stays 1 for an affine transform)
    base = make_cylinder(capped, n)
    want = base.positions.astype(np.float64) @ m3.T + m64[:3, 3]
    np.testing.assert_allclose(mesh.positions, want, rtol=0, atol=1e-5 * np.abs(want).max())

    normals = mesh.normals.astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1, rtol=0, atol=4 * EPS32)
    axis = unit(m3 @ [1, 0, 0])
    sec = parts(mesh, n)
    # shell normals (0, y, z) are perpendicular to the axis in object space, so to the
    # transformed axis after the normal matrix
    assert np.abs(normals[sec["shell"]] @ axis).max() <= tol
    if capped:
        # cap normals are perpendicular to the transformed cap plane (spanned by M3 y, M3 z)
        # and point away from the cylinder: -axis at x=0, +axis at x=1
        cap_tangents = unit(np.stack([m3 @ [0, 1, 0], m3 @ [0, 0, 1]]))
        for name, sign in (("cap0", -1), ("cap1", 1)):
            assert np.abs(normals[sec[name]] @ cap_tangents.T).max() <= tol
            assert np.all(sign * (normals[sec[name]] @ axis) > 0)

    # Each triangle's geometric normal against its three vertex normals. The transformed
    # geometric normal is det(M3) * N g, the vertex normal N n; in object space g and n are at
    # most pi/n apart, and a linear map of condition number k keeps the sign of the dot
    # product of two unit vectors theta apart whenever k * tan(theta / 2) < 1.
    assume(cond3(m) * np.tan(np.pi / (2 * n)) < 0.9)
    det = np.linalg.det(m3)
    dots = np.einsum("tj,tkj->tk", unit(face_normals(mesh)), normals.reshape(-1, 3, 3))
    if det > 0:
        assert np.all(dots > 0)
    else:  # a mirror turns the winding inside out: every triangle then faces inward
        assert np.all(dots < 0)


@PROPS
@given(affine_matrices(shear=False, mirror=False))
def test_cylinder_cap_normals_lie_along_the_axis_without_shear(m):
    # rotation @ diagonal scale: N e_x = R S^-1 e_x is parallel to M3 e_x = R S e_x
    mesh = make_cylinder(True, 16, (1, 1, 1), m)
    axis = unit(m.astype(np.float64)[:3, :3] @ [1, 0, 0])
    np.testing.assert_allclose(mesh.normals[9 * 16 :], np.tile(axis, (48, 1)), rtol=0, atol=16 * EPS32 * cond3(m))
    np.testing.assert_allclose(mesh.normals[6 * 16 : 9 * 16], np.tile(-axis, (48, 1)), rtol=0, atol=16 * EPS32 * cond3(m))


def test_cylinder_rejects_bad_arguments():
    for subdivs in (2, 0, True, 3.0, "8"):
        with pytest.raises(ValueError, match="subdivs"):
            make_cylinder(True, subdivs)
    with pytest.raises(ValueError, match="color"):
        make_cylinder(True, 8, (1, 1))
    with pytest.raises(ValueError, match="pre_transform"):
        make_cylinder(True, 8, (1, 1, 1), np.eye(3))
    with pytest.raises(SingularMatrixError):
        make_cylinder(True, 8, (1, 1, 1), vmlib.make_scaling(1, 0, 1))


# --- SimpleMeshData ---------------------------------------------------------------------


def tri_soup(t: int = 2) -> dict:
    rng = np.random.default_rng(t)
    return {k: rng.standard_normal((3 * t, 3)).astype(F32) for k in ("positions", "colors", "normals")}


def test_simple_mesh_data_converts_and_counts():
    mesh = SimpleMeshData([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[1, 1, 1]] * 3, np.zeros((3, 3), np.float64))
    assert mesh.positions.dtype == mesh.normals.dtype == np.float32 and mesh.positions.flags.c_contiguous
    assert (mesh.vertex_count, mesh.triangle_count, mesh.is_indexed) == (3, 1, False)
    np.testing.assert_array_equal(mesh.triangles(), [[0, 1, 2]])
    idx = SimpleMeshData(mesh.positions, mesh.colors, mesh.normals, [0, 1, 2, 2, 1, 0])
    assert idx.indices.dtype == np.uint32 and idx.triangle_count == 2
    np.testing.assert_array_equal(idx.triangles(), [[0, 1, 2], [2, 1, 0]])


@pytest.mark.parametrize(
    "change, match",
    [
        ({"positions": np.zeros((6, 2))}, r"positions: expected shape \(N, 3\)"),
        ({"colors": np.zeros(18)}, r"colors: expected shape \(N, 3\)"),
        ({"normals": np.zeros((3, 3))}, "normals: 3 rows, but positions has 6"),
        ({"positions": np.zeros((4, 3)), "colors": np.zeros((4, 3)), "normals": np.zeros((4, 3))}, "multiple of 3 vertices, got 4"),
        ({"indices": np.zeros((3, 1), int)}, r"indices: expected shape \(I,\)"),
        ({"indices": np.array([0, 1, -1])}, "non-negative integers"),
        ({"indices": np.array([0.0, 1.0, 2.0])}, "non-negative integers"),
        ({"indices": np.array([0, 1, 2, 3])}, "count 4 is not a multiple of 3"),
        ({"indices": np.array([0, 1, 5, 6, 0, 1])}, r"indices\[3\] = 6 >= vertex count 6"),
    ],
)
def test_simple_mesh_data_validation(change, match):
    with pytest.raises(ValueError, match=match):
        SimpleMeshData(**{**tri_soup(), **change})


# --- soup <-> indexed, concatenate ------------------------------------------------------

pool_values = st.sampled_from([0.0, -0.0, 1.0, -2.5, 1e-30, 3.0e38, np.nan])


@st.composite
def soups(draw):
    """Soups whose vertices repeat (drawn from a small pool), including -0.0 and NaN."""
    pool = np.array(draw(st.lists(st.lists(pool_values, min_size=9, max_size=9), min_size=1, max_size=6)), F32)
    picks = draw(st.lists(st.integers(0, len(pool) - 1), min_size=0, max_size=8).map(lambda x: x * 3))
    rows = pool[picks] if picks else np.zeros((0, 9), F32)
    return SimpleMeshData(rows[:, 0:3], rows[:, 3:6], rows[:, 6:9])


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint32)


@settings(max_examples=60, deadline=None)
@given(soups())
def test_to_indexed_round_trip_is_bit_exact(soup):
    indexed = to_indexed(soup)
    assert indexed.is_indexed and indexed.indices.dtype == np.uint32
    back = to_soup(indexed)
    for name in ("positions", "colors", "normals"):
        np.testing.assert_array_equal(bits(getattr(back, name)), bits(getattr(soup, name)))
    # vertices are merged only when all 9 values are bit-identical, in order of first use
    rows = np.concatenate([indexed.positions, indexed.colors, indexed.normals], axis=1)
    assert len({bits(r).tobytes() for r in rows}) == indexed.vertex_count
    if indexed.indices.size:
        first_use = np.unique(indexed.indices, return_index=True)[1]
        assert np.all(np.diff(first_use) > 0) and indexed.indices[0] == 0


def test_to_indexed_merges_and_to_soup_passes_soups_through():
    soup = tri_soup(1)
    soup = SimpleMeshData(*(np.concatenate([soup[k], soup[k]]) for k in ("positions", "colors", "normals")))
    indexed = to_indexed(soup)
    assert indexed.vertex_count == 3
    np.testing.assert_array_equal(indexed.indices, [0, 1, 2, 0, 1, 2])
    assert to_soup(soup) is soup


def test_concatenate():
    a = SimpleMeshData(**tri_soup(1))
    b_soup = SimpleMeshData(**tri_soup(2))
    b = to_indexed(b_soup)
    both = concatenate(a, b)  # soup + indexed -> soup
    assert not both.is_indexed and both.vertex_count == 9
    np.testing.assert_array_equal(both.positions, np.concatenate([a.positions, b_soup.positions]))
    ai, bi = to_indexed(a), b
    joined = concatenate(ai, bi)  # indexed + indexed stays indexed, b's indices offset
    assert joined.is_indexed
    np.testing.assert_array_equal(joined.indices, np.concatenate([ai.indices, bi.indices + ai.vertex_count]))
    for name in ("positions", "colors", "normals"):
        np.testing.assert_array_equal(getattr(to_soup(joined), name), getattr(both, name))


def test_empty_meshes():
    empty = SimpleMeshData(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    assert empty.triangle_count == 0 and to_indexed(empty).vertex_count == 0
    assert concatenate(empty, empty).vertex_count == 0
