"""Hypothesis strategies for random invertible affine transforms and vectors (shared by tests)."""

from __future__ import annotations

import numpy as np
from hypothesis import assume
from hypothesis import strategies as st

from softraster import vmlib

angles = st.floats(-np.pi, np.pi, allow_nan=False)
scales = st.floats(0.2, 5.0).flatmap(lambda s: st.sampled_from([s, -s]))  # negative: mirrors
shears = st.floats(-1.0, 1.0)
offsets = st.floats(-100.0, 100.0)


def cond3(m) -> float:
    """Condition number of the upper-left 3x3 of ``m`` (in float64)."""
    return float(np.linalg.cond(np.asarray(m, np.float64)[:3, :3]))


@st.composite
def affine_matrices(draw, shear: bool = True, mirror: bool = True, max_cond: float = 200.0) -> np.ndarray:
    """``T @ Rz @ Ry @ Rx @ Shear @ S``, ``(4, 4) float32``, condition number <= ``max_cond``.

    Rotations by any angle, non-uniform scales in ``[0.2, 5]`` (negative ones when
    ``mirror``), shears up to 1 in the upper triangle (when ``shear``), translations up to
    100. The bound on the condition number keeps float32 round-off small against the
    tolerances the properties state.
    """
    sx, sy, sz = (draw(scales) if mirror else abs(draw(scales)) for _ in range(3))
    m = vmlib.make_scaling(sx, sy, sz)
    if shear:
        sh = np.eye(4, dtype=np.float32)
        sh[0, 1], sh[0, 2], sh[1, 2] = draw(shears), draw(shears), draw(shears)
        m = sh @ m
    m = vmlib.make_rotation_z(draw(angles)) @ vmlib.make_rotation_y(draw(angles)) @ vmlib.make_rotation_x(draw(angles)) @ m
    m = vmlib.make_translation((draw(offsets), draw(offsets), draw(offsets))) @ m
    assume(cond3(m) <= max_cond)
    return m.astype(np.float32)


@st.composite
def rotations(draw) -> np.ndarray:
    """``Rz @ Ry @ Rx`` with any angles, ``(4, 4) float32``."""
    return vmlib.make_rotation_z(draw(angles)) @ vmlib.make_rotation_y(draw(angles)) @ vmlib.make_rotation_x(draw(angles))


@st.composite
def unit_vectors(draw) -> np.ndarray:
    """A unit 3-vector, ``(3,) float64``."""
    v = np.array([draw(st.floats(-1, 1)) for _ in range(3)])
    assume(np.linalg.norm(v) > 0.1)
    return v / np.linalg.norm(v)


@st.composite
def normal_and_tangent(draw) -> tuple[np.ndarray, np.ndarray]:
    """``(n, t)``: unit 3-vectors with ``t`` perpendicular to ``n``, ``float64``."""
    n, w = draw(unit_vectors()), draw(unit_vectors())
    t = w - np.dot(w, n) * n
    assume(np.linalg.norm(t) > 0.1)
    return n, t / np.linalg.norm(t)
