"""vmlib, the course's matrix library, under its own names.

Conventions (``docs/PIPELINE.md``, "Coordinates and matrices"):

* every matrix is a NumPy ``(4, 4)`` or ``(3, 3)`` ``float32`` array, **row-major**, acting
  on column vectors: ``p' = M @ p``; ``A @ B`` applies ``B`` first;
* a GL program uploads such a matrix with ``transpose=GL_TRUE``;
* angles are radians.

The functions mirror the C++ ``vmlib`` (``mat44.hpp``, ``mat33.hpp``, ``vec3.hpp``) and compute
in ``float32`` as the C++ does, except :func:`invert`, which solves in ``float64`` and rounds
once: the course's straight-line cofactor program loses a few more bits, and the inverse is
CPU-side state (the GPU never sees anything but the rounded result).
"""

from __future__ import annotations

import numpy as np

from .errors import SingularMatrixError

F32 = np.float32

#: Largest condition number :func:`invert` accepts (after power-of-two row and column scaling,
#: see there): beyond ``1 / eps(float32)`` the inverse has no correct float32 digit left, so a
#: "successful" inverse would be noise.
MAX_CONDITION = 1.0 / float(np.finfo(np.float32).eps)


def _mat(values) -> np.ndarray:
    return np.array(values, dtype=F32)


def identity() -> np.ndarray:
    """The ``(4, 4) float32`` identity."""
    return np.eye(4, dtype=F32)


def make_rotation_x(angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about +x (counter-clockwise looking down +x).

    ``[1,1]=c, [1,2]=-s, [2,1]=s, [2,2]=c``; returns ``(4, 4) float32``.
    """
    c, s = np.cos(F32(angle)), np.sin(F32(angle))
    return _mat([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def make_rotation_y(angle: float) -> np.ndarray:
    """Rotation about +y: ``[0,0]=c, [0,2]=s, [2,0]=-s, [2,2]=c``; ``(4, 4) float32``."""
    c, s = np.cos(F32(angle)), np.sin(F32(angle))
    return _mat([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]])


def make_rotation_z(angle: float) -> np.ndarray:
    """Rotation about +z: ``[0,0]=c, [0,1]=-s, [1,0]=s, [1,1]=c``; ``(4, 4) float32``."""
    c, s = np.cos(F32(angle)), np.sin(F32(angle))
    return _mat([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])


def make_translation(t) -> np.ndarray:
    """Translation by ``t = (tx, ty, tz)``, in the last column; ``(4, 4) float32``."""
    tx, ty, tz = (F32(v) for v in _vec3(t, "translation"))
    return _mat([[1, 0, 0, tx], [0, 1, 0, ty], [0, 0, 1, tz], [0, 0, 0, 1]])


def make_scaling(sx: float, sy: float, sz: float) -> np.ndarray:
    """Scaling by ``(sx, sy, sz)`` on the diagonal; ``(4, 4) float32``."""
    return _mat([[sx, 0, 0, 0], [0, sy, 0, 0], [0, 0, sz, 0], [0, 0, 0, 1]])


def make_perspective_projection(fov_y: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL perspective projection (``gluPerspective`` layout), ``(4, 4) float32``.

    ``s = 1/tan(fov_y/2)``: ``[0,0]=s/aspect, [1,1]=s, [2,2]=-(f+n)/(f-n),
    [2,3]=-2fn/(f-n), [3,2]=-1``, all else 0. Raises ``ValueError`` for a field of view
    outside (0, pi), a non-positive aspect, or planes without ``0 < near < far``.
    """
    for name, v in (("fov_y", fov_y), ("aspect", aspect), ("near", near), ("far", far)):
        if not np.isfinite(v):
            raise ValueError(f"make_perspective_projection: {name} must be finite, got {v!r}")
    if not 0.0 < fov_y < np.pi:
        raise ValueError(f"make_perspective_projection: fov_y must be in (0, pi) radians, got {fov_y!r}")
    if aspect <= 0.0:
        raise ValueError(f"make_perspective_projection: aspect must be > 0, got {aspect!r}")
    if not 0.0 < near < far:
        raise ValueError(f"make_perspective_projection: need 0 < near < far, got near={near!r}, far={far!r}")
    n, f = F32(near), F32(far)
    s = F32(1.0) / np.tan(F32(fov_y) / F32(2.0))
    m = np.zeros((4, 4), dtype=F32)
    m[0, 0] = s / F32(aspect)
    m[1, 1] = s
    m[2, 2] = -(f + n) / (f - n)
    m[2, 3] = F32(-2.0) * f * n / (f - n)
    m[3, 2] = -1.0
    return m


def invert(m) -> np.ndarray:
    """General inverse of a ``(4, 4)`` matrix, ``float32``.

    Raises :class:`~softraster.errors.SingularMatrixError` (a ``ValueError``) when ``m`` holds
    a non-finite value, is singular to float32 precision, or has an inverse beyond float32's
    range, instead of returning inf/nan as a cofactor program would.

    "Singular to float32 precision" is a condition number above :data:`MAX_CONDITION` of ``m``
    with its rows and columns first scaled by powers of two to a largest entry of about 1.
    The scaling is exact and leaves the inverse as it is, but it keeps units out of the test:
    the plain condition number of a translation by ``t`` is about ``t**2``, and that of a
    uniform scaling by ``s`` is ``1/s``, yet both invert exactly.
    """
    m64 = _square(m, 4, "invert").astype(np.float64)
    if not np.all(np.isfinite(m64)):
        raise SingularMatrixError(f"invert: matrix has non-finite entries:\n{m64}")
    cond = _equilibrated_condition(m64)
    if not np.isfinite(cond) or cond > MAX_CONDITION:
        raise SingularMatrixError(
            f"invert: matrix is singular to float32 precision (condition number {cond:.3g} "
            f"> {MAX_CONDITION:.3g} after row and column scaling):\n{m64}"
        )
    with np.errstate(over="ignore"):
        inv = np.linalg.inv(m64).astype(F32)
    if not np.all(np.isfinite(inv)):
        raise SingularMatrixError(f"invert: the inverse overflows float32:\n{m64}")
    return inv


def invert_stack(ms) -> np.ndarray:
    """:func:`invert` of each matrix of an ``(N, 4, 4)`` stack, ``(N, 4, 4) float32``, the same
    bits (NumPy's stacked ``cond`` and ``inv`` run their per-matrix routines in a loop), at a
    fraction of the per-call cost. Raises what :func:`invert` raises for the first matrix that
    fails its test."""
    a = np.asarray(ms, dtype=F32)
    if a.ndim != 3 or a.shape[1:] != (4, 4):
        raise ValueError(f"invert_stack: expected an (N, 4, 4) stack of matrices, got shape {a.shape}")
    m64 = a.astype(np.float64)
    if np.all(np.isfinite(m64)) and np.all(_equilibrated_condition(m64) <= MAX_CONDITION):
        with np.errstate(over="ignore"):
            inv = np.linalg.inv(m64).astype(F32)
        if np.all(np.isfinite(inv)):
            return inv
    return np.stack([invert(m) for m in a])  # (raises for the first that fails)


def _equilibrated_condition(m64: np.ndarray):
    """Condition number of ``D1 @ m64 @ D2``, ``D1``, ``D2`` powers of two (inf for a zero
    row/column): a float for one matrix, an ``(N,)`` array for a stack ``(N, n, n)``."""
    a = m64.copy()
    zero = np.zeros(a.shape[:-2], dtype=bool)
    for axis in (-1, -2):  # rows, then columns
        peak = np.abs(a).max(axis=axis, keepdims=True)
        zero |= np.any(peak == 0, axis=(-2, -1))
        a = a * np.ldexp(1.0, -np.frexp(peak)[1])  # exact: only exponents change (a zero peak scales by 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(zero, np.inf, np.linalg.cond(a))
    return float(cond) if cond.ndim == 0 else cond


def transpose(m) -> np.ndarray:
    """Transpose of a square matrix, ``float32``."""
    return np.ascontiguousarray(np.asarray(m, dtype=F32).T)


def mat44_to_mat33(m) -> np.ndarray:
    """Upper-left ``(3, 3)`` of a ``(4, 4)`` matrix, ``float32``."""
    return np.ascontiguousarray(_square(m, 4, "mat44_to_mat33")[:3, :3])


def normal_matrix(m) -> np.ndarray:
    """``mat44_to_mat33(transpose(invert(m)))``: the ``(3, 3) float32`` normal matrix.

    Maps object-space normals so that they stay perpendicular to transformed tangents
    ``mat44_to_mat33(m) @ t``. Compute it once per transform (it inverts a matrix).
    """
    return mat44_to_mat33(transpose(invert(m)))


def dot(a, b) -> np.float32:
    """``a . b`` of two 3-vectors, float32."""
    a, b = _vec3(a, "dot"), _vec3(b, "dot")
    return F32(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


def cross(a, b) -> np.ndarray:
    """``a x b`` of two 3-vectors, ``(3,) float32`` (right-handed)."""
    a, b = _vec3(a, "cross"), _vec3(b, "cross")
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]], dtype=F32
    )


def normalize(v) -> np.ndarray:
    """``v / |v|`` as ``(3,) float32``; raises ``ValueError`` for a zero or non-finite ``v``."""
    v = _vec3(v, "normalize")
    length = np.sqrt(dot(v, v))
    if not np.isfinite(length) or length == 0:
        raise ValueError(f"normalize: cannot normalise {v.tolist()} (length {length})")
    return (v / length).astype(F32)


def _vec3(v, who: str) -> np.ndarray:
    a = np.asarray(v, dtype=F32)
    if a.shape != (3,):
        raise ValueError(f"{who}: expected a 3-vector, got shape {a.shape}")
    return a


def _square(m, n: int, who: str) -> np.ndarray:
    a = np.asarray(m, dtype=F32)
    if a.shape != (n, n):
        raise ValueError(f"{who}: expected a ({n}, {n}) matrix, got shape {a.shape}")
    return a
