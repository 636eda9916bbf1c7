"""vmlib against ``docs/PIPELINE.md`` ("Coordinates and matrices"), and the normal matrix's laws."""

from __future__ import annotations

import numpy as np
import pytest
from _affine import affine_matrices, cond3, normal_and_tangent, rotations, unit_vectors
from hypothesis import HealthCheck, find, given, settings
from hypothesis import strategies as st

from softraster import vmlib
from softraster.errors import SingularMatrixError

F32 = np.float32
EPS32 = float(np.finfo(np.float32).eps)
PROPS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])


def expected(entries: dict, diagonal_one=()) -> np.ndarray:
    m = np.zeros((4, 4), np.float32)
    for k in diagonal_one:
        m[k, k] = 1
    for (i, j), v in entries.items():
        m[i, j] = v
    return m


# --- each function against its docs/PIPELINE.md entry, exactly ---------------------------------


@pytest.mark.parametrize("angle", [0.0, 0.3, -1.2, np.pi / 2, np.pi, 2.5])
def test_rotations_have_the_documented_entries(angle):
    c, s = np.cos(F32(angle)), np.sin(F32(angle))
    rx = expected({(1, 1): c, (1, 2): -s, (2, 1): s, (2, 2): c}, diagonal_one=(0, 3))
    ry = expected({(0, 0): c, (0, 2): s, (2, 0): -s, (2, 2): c}, diagonal_one=(1, 3))
    rz = expected({(0, 0): c, (0, 1): -s, (1, 0): s, (1, 1): c}, diagonal_one=(2, 3))
    for got, want in ((vmlib.make_rotation_x(angle), rx), (vmlib.make_rotation_y(angle), ry), (vmlib.make_rotation_z(angle), rz)):
        assert got.dtype == np.float32 and got.shape == (4, 4)
        np.testing.assert_array_equal(got, want)


def test_rotations_are_right_handed_counter_clockwise():
    # a quarter turn about x takes y to z, about y takes z to x, about z takes x to y
    q = np.pi / 2
    tol = 1e-7  # cos(pi/2) in float32 is -4.4e-8, not 0
    np.testing.assert_allclose(vmlib.make_rotation_x(q) @ [0, 1, 0, 1], [0, 0, 1, 1], atol=tol)
    np.testing.assert_allclose(vmlib.make_rotation_y(q) @ [0, 0, 1, 1], [1, 0, 0, 1], atol=tol)
    np.testing.assert_allclose(vmlib.make_rotation_z(q) @ [1, 0, 0, 1], [0, 1, 0, 1], atol=tol)


def test_translation_and_scaling():
    t = vmlib.make_translation((1.5, -2, 3))
    np.testing.assert_array_equal(t, expected({(0, 3): 1.5, (1, 3): -2, (2, 3): 3}, diagonal_one=range(4)))
    np.testing.assert_array_equal(t @ np.array([1, 1, 1, 1], F32), [2.5, -1, 4, 1])
    s = vmlib.make_scaling(2, -3, 0.5)
    np.testing.assert_array_equal(s, expected({(0, 0): 2, (1, 1): -3, (2, 2): 0.5, (3, 3): 1}))
    assert t.dtype == s.dtype == np.float32
    with pytest.raises(ValueError, match="translation"):
        vmlib.make_translation((1, 2))


def test_identity():
    np.testing.assert_array_equal(vmlib.identity(), np.eye(4))
    assert vmlib.identity().dtype == np.float32


def test_perspective_projection_entries():
    fov, aspect, n, f = np.radians(60), 1280 / 720, 0.1, 100.0
    p = vmlib.make_perspective_projection(fov, aspect, n, f)
    s = 1 / np.tan(fov / 2)
    want = {(0, 0): s / aspect, (1, 1): s, (2, 2): -(f + n) / (f - n), (2, 3): -2 * f * n / (f - n), (3, 2): -1}
    assert p.dtype == np.float32
    for (i, j), v in want.items():
        # the function computes in float32 (as the C++ does): a few float32 roundings
        assert p[i, j] == pytest.approx(v, rel=4 * EPS32)
    mask = np.ones((4, 4), bool)
    for ij in want:
        mask[ij] = False
    np.testing.assert_array_equal(p[mask], 0)  # "rest 0", exactly
    # the near plane maps to z_ndc = -1, the far one to +1
    for z, z_ndc in ((-n, -1.0), (-f, 1.0)):
        clip = p.astype(np.float64) @ [0, 0, z, 1]
        assert clip[2] / clip[3] == pytest.approx(z_ndc, abs=1e-5)


@pytest.mark.parametrize(
    "args", [(0.0, 1, 0.1, 10), (np.pi, 1, 0.1, 10), (1, 0, 0.1, 10), (1, 1, 0, 10), (1, 1, 2, 1), (1, 1, 1, 1), (np.nan, 1, 0.1, 10), (1, 1, 0.1, np.inf)]
)
def test_perspective_projection_rejects_bad_arguments(args):
    with pytest.raises(ValueError, match="make_perspective_projection"):
        vmlib.make_perspective_projection(*args)


def test_transpose_and_mat44_to_mat33():
    m = np.arange(16, dtype=F32).reshape(4, 4)
    np.testing.assert_array_equal(vmlib.transpose(m), m.T)
    assert vmlib.transpose(m).flags.c_contiguous
    np.testing.assert_array_equal(vmlib.mat44_to_mat33(m), [[0, 1, 2], [4, 5, 6], [8, 9, 10]])
    with pytest.raises(ValueError, match="mat44_to_mat33"):
        vmlib.mat44_to_mat33(np.eye(3))


def test_invert_exact_cases():
    # powers of two and translations invert exactly in float
    np.testing.assert_array_equal(vmlib.invert(vmlib.make_scaling(2, 4, -8)), vmlib.make_scaling(0.5, 0.25, -0.125))
    np.testing.assert_array_equal(vmlib.invert(vmlib.make_translation((1, -2, 3))), vmlib.make_translation((-1, 2, -3)))
    np.testing.assert_array_equal(vmlib.invert(vmlib.identity()), np.eye(4))
    assert vmlib.invert(vmlib.identity()).dtype == np.float32


@pytest.mark.parametrize(
    "m",
    [
        np.zeros((4, 4)),
        vmlib.make_scaling(1, 1, 0),
        np.ones((4, 4)),
        np.array([[1, 2, 3, 4], [2, 4, 6, 8], [0, 0, 1, 0], [0, 0, 0, 1]]),  # two dependent rows
        # invertible in the reals, but rows parallel to within float32's epsilon
        np.array([[1, 1, 0, 0], [1, 1 + 2.0**-23, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
        vmlib.make_scaling(1e-39, 1, 1),  # the inverse, 1e39, overflows float32
    ],
    ids=["zero", "flat-scale", "ones", "dependent-rows", "ill-conditioned", "inverse-overflows"],
)
def test_invert_singular_raises(m):
    with pytest.raises(SingularMatrixError, match="singular|overflows"):
        vmlib.invert(m)


@pytest.mark.parametrize(
    "m, inverse",
    [
        # a plain condition number would call these singular (about t**2 = 1e12, and 1/s = 1e8)
        (vmlib.make_translation((1e6, -3e4, 5000)), vmlib.make_translation((-1e6, 3e4, -5000))),
        (vmlib.make_scaling(2.0**-27, 2.0**-27, 2.0**-27), vmlib.make_scaling(2.0**27, 2.0**27, 2.0**27)),
        (vmlib.make_scaling(1, 1, 2.0**-30), vmlib.make_scaling(1, 1, 2.0**30)),  # a flattening, not singular
    ],
    ids=["far-translation", "tiny-uniform-scale", "tiny-axis-scale"],
)
def test_invert_is_scale_invariant(m, inverse):
    np.testing.assert_array_equal(vmlib.invert(m), inverse)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_invert_non_finite_raises(bad):
    m = np.eye(4, dtype=F32)
    m[1, 2] = bad
    with pytest.raises(SingularMatrixError, match="non-finite"):
        vmlib.invert(m)
    assert issubclass(SingularMatrixError, ValueError)


def test_normal_matrix_exact_cases():
    np.testing.assert_array_equal(vmlib.normal_matrix(vmlib.make_translation((5, 6, 7))), np.eye(3))
    np.testing.assert_array_equal(vmlib.normal_matrix(vmlib.make_scaling(2, 4, 8)), np.diag([0.5, 0.25, 0.125]))
    with pytest.raises(SingularMatrixError):
        vmlib.normal_matrix(vmlib.make_scaling(1, 0, 1))


def test_dot_cross_normalize():
    assert vmlib.dot((1, 2, 3), (4, -5, 6)) == 12
    assert isinstance(vmlib.dot((1, 0, 0), (1, 0, 0)), np.float32)
    np.testing.assert_array_equal(vmlib.cross((1, 0, 0), (0, 1, 0)), [0, 0, 1])  # right-handed
    np.testing.assert_array_equal(vmlib.cross((0, 1, 0), (0, 0, 1)), [1, 0, 0])
    np.testing.assert_array_equal(vmlib.cross((1, 2, 3), (4, 5, 6)), [-3, 6, -3])
    np.testing.assert_array_equal(vmlib.normalize((0, 3, 4)), np.array([0, 0.6, 0.8], F32))  # 3/5, 4/5 correctly rounded
    assert vmlib.normalize((0, 3, 4)).dtype == np.float32
    for bad in ((0, 0, 0), (np.nan, 1, 0)):
        with pytest.raises(ValueError, match="normalize"):
            vmlib.normalize(bad)
    with pytest.raises(ValueError, match="3-vector"):
        vmlib.cross((1, 2), (3, 4))


# --- properties of the normal matrix over random invertible affine transforms --------------
# Evaluated in float64 from the float32 matrices: the only error then is invert's single
# float32 rounding (relative 2**-24 per entry), amplified at most by the condition number.


def tolerance(m) -> float:
    return 16 * EPS32 * cond3(m)


def perpendicularity(nmat, m3, n, t) -> float:
    """|cos| of the angle between the mapped normal and the mapped tangent."""
    a, b = np.asarray(nmat, np.float64) @ n, np.asarray(m3, np.float64) @ t
    return abs(np.dot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b))


@PROPS
@given(affine_matrices(), normal_and_tangent())
def test_normal_stays_perpendicular_to_transformed_tangents(m, nt):
    n, t = nt
    assert perpendicularity(vmlib.normal_matrix(m), vmlib.mat44_to_mat33(m), n, t) <= tolerance(m)


@PROPS
@given(affine_matrices(), unit_vectors())
def test_normal_keeps_its_side(m, n):
    # (N n) . (M3 n) = n^T M3^-1 M3 n = |n|^2 = 1 exactly in real arithmetic, so > 0 always
    got = np.dot(vmlib.normal_matrix(m).astype(np.float64) @ n, vmlib.mat44_to_mat33(m).astype(np.float64) @ n)
    assert got > 0
    assert got == pytest.approx(1.0, abs=tolerance(m))


@PROPS
@given(affine_matrices(), st.tuples(*[st.floats(-1000, 1000)] * 3))
def test_translation_does_not_change_the_normal_matrix(m, t):
    moved = vmlib.make_translation(t) @ m
    # equal in real arithmetic; the float32 product T @ m only changes the last column, and
    # the upper-left block of the inverse comes out of the LU within 1 ulp of each other
    np.testing.assert_allclose(vmlib.normal_matrix(moved), vmlib.normal_matrix(m), rtol=0, atol=tolerance(m) * np.abs(vmlib.normal_matrix(m)).max())


@PROPS
@given(rotations())
def test_normal_matrix_of_a_rotation_is_the_rotation(r):
    # R^-T = R for an orthogonal R; the float32 R is orthogonal only to about eps32 (its
    # entries are rounded cos/sin), so the inverse transpose differs from it by a few ulp
    np.testing.assert_allclose(vmlib.normal_matrix(r), vmlib.mat44_to_mat33(r), rtol=0, atol=4 * EPS32)


@PROPS
@given(affine_matrices())
def test_invert_times_m_is_identity(m):
    # float32 inverse times float32 m, multiplied in float64: off by the inverse's rounding,
    # which the condition number amplifies
    got = vmlib.invert(m).astype(np.float64) @ m.astype(np.float64)
    np.testing.assert_allclose(got, np.eye(4), rtol=0, atol=tolerance(m) * max(1.0, np.abs(m).max()))


def test_the_wrong_normal_matrix_breaks_perpendicularity_direct():
    # non-uniform scale then a rotation: the upper-left 3x3 itself is not a normal matrix
    m = vmlib.make_rotation_z(0.7) @ vmlib.make_scaling(2, 1, 1)
    n, t = np.array([1, 1, 0]) / np.sqrt(2), np.array([1, -1, 0]) / np.sqrt(2)
    m3 = vmlib.mat44_to_mat33(m)
    assert perpendicularity(m3, m3, n, t) > 0.5  # cos = 3/5 in real arithmetic
    assert perpendicularity(vmlib.normal_matrix(m), m3, n, t) <= tolerance(m)


def test_the_wrong_normal_matrix_breaks_perpendicularity_found():
    # hypothesis finds a counter-example for M3 in place of its inverse transpose
    def violated(args):
        m, (n, t) = args
        m3 = vmlib.mat44_to_mat33(m)
        return perpendicularity(m3, m3, n, t) > 0.1

    m, (n, t) = find(
        st.tuples(affine_matrices(), normal_and_tangent()),
        violated,
        settings=settings(max_examples=500, database=None, suppress_health_check=[HealthCheck.filter_too_much]),
    )
    assert perpendicularity(vmlib.normal_matrix(m), vmlib.mat44_to_mat33(m), n, t) <= tolerance(m)


def test_invert_stack_gives_invert_of_each_matrix_bit_for_bit():
    rng = np.random.default_rng(7)
    ms = [vmlib.make_translation(tuple(rng.normal(size=3) * 100)) @ vmlib.make_scaling(*(rng.uniform(0.01, 50, 3)))
          @ vmlib.make_rotation_y(float(rng.uniform(0, 6))) for _ in range(20)]
    ms += [rng.normal(size=(4, 4)).astype(np.float32) for _ in range(20)]
    got = vmlib.invert_stack(ms)
    assert got.dtype == np.float32 and got.shape == (40, 4, 4)
    for m, inv in zip(ms, got):
        assert vmlib.invert(m).tobytes() == inv.tobytes()


@pytest.mark.parametrize("bad", [np.zeros((4, 4)), np.diag([1.0, 1.0, 0.0, 1.0]), np.full((4, 4), np.nan),
                                 np.diag([1e-39, 1.0, 1.0, 1.0])])  # (the last: its inverse overflows float32)
def test_invert_stack_raises_what_invert_raises_for_the_first_singular_matrix(bad):
    stack = [vmlib.identity(), np.asarray(bad, np.float32), vmlib.make_scaling(2, 2, 2)]
    with pytest.raises(SingularMatrixError) as single:
        vmlib.invert(np.asarray(bad, np.float32))
    with pytest.raises(SingularMatrixError) as stacked:
        vmlib.invert_stack(stack)
    assert str(stacked.value) == str(single.value)


def test_invert_stack_refuses_a_wrong_shape():
    with pytest.raises(ValueError, match=r"\(N, 4, 4\)"):
        vmlib.invert_stack(np.eye(4))
