"""Hypothesis strategies for softraster's inputs: transforms, triangles, meshes, cameras, scenes.

Use them in your own tests (``pip install softraster[test]``)::

    from hypothesis import given
    from softraster.testing import strategies as sst

    @given(sst.affine_transforms())
    def test_something(m): ...

Every strategy returns ``float32`` arrays in the layouts the pipeline takes (row-major
matrices acting on column vectors). Triangles in window space come as **integer fixed-point
coordinates in image orientation** (256 steps per pixel, ``y`` down), the rasterizer's own
numbers: :func:`softraster.testing.fixed_to_ndc` turns them into NDC that snap back to exactly
those integers, so a test can reason about coverage with exact integer arithmetic.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume
from hypothesis import strategies as st

from .. import vmlib
from ..mesh import SimpleMeshData
from ..scene import Draw, DirectionalLight, OrbitCamera, Scene
from . import ONE, fixed_to_ndc

F32 = np.float32

__all__ = [
    "condition_number", "angles", "rotations", "affine_transforms", "unit_vectors",
    "fixed_point_triangles", "fans", "edge_pairs", "ndc_triangles", "meshes",
    "orbit_cameras", "directional_lights", "scenes", "image_sizes",
]

#: Angles in radians, a full turn each way.
angles = st.floats(-math.pi, math.pi, allow_nan=False, allow_infinity=False)


def condition_number(m) -> float:
    """2-norm condition number of the upper-left 3x3 of ``m`` (float64)."""
    return float(np.linalg.cond(np.asarray(m, np.float64)[:3, :3]))


@st.composite
def rotations(draw) -> np.ndarray:
    """``Rz @ Ry @ Rx`` with any angles, ``(4, 4) float32`` (vmlib's rotations)."""
    return (vmlib.make_rotation_z(draw(angles)) @ vmlib.make_rotation_y(draw(angles))
            @ vmlib.make_rotation_x(draw(angles))).astype(F32)


@st.composite
def affine_transforms(draw, max_condition: float = 100.0, shear: bool = True, mirror: bool = True,
                      max_translation: float = 10.0, max_scale: float = 4.0) -> np.ndarray:
    """Invertible affine ``T @ R @ H @ S``, ``(4, 4) float32``, condition number <= ``max_condition``.

    ``S``: non-uniform scales with magnitudes in ``[1/max_scale, max_scale]``, negative ones
    (mirrors) when ``mirror``; ``H``: shears up to 1 in the upper triangle when ``shear``;
    ``R``: any rotation; ``T``: translations up to ``max_translation``. The bound on the
    condition number (checked, not hoped for) keeps float32 round-off predictable.
    """
    mag = st.floats(1.0 / max_scale, max_scale, allow_nan=False)
    sign = st.sampled_from([1.0, -1.0]) if mirror else st.just(1.0)
    s = [draw(mag) * draw(sign) for _ in range(3)]
    m = vmlib.make_scaling(*s)
    if shear:
        h = np.eye(4, dtype=F32)
        h[0, 1], h[0, 2], h[1, 2] = (draw(st.floats(-1.0, 1.0)) for _ in range(3))
        m = h @ m
    m = draw(rotations()) @ m
    if max_translation:
        t = st.floats(-max_translation, max_translation, allow_nan=False)
        m = vmlib.make_translation((draw(t), draw(t), draw(t))) @ m
    assume(condition_number(m) <= max_condition)
    return np.ascontiguousarray(m, dtype=F32)


@st.composite
def unit_vectors(draw) -> np.ndarray:
    """A unit 3-vector, ``(3,) float32``."""
    v = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(3)])
    if np.linalg.norm(v) <= 0.1:  # (nearly) zero: an axis instead of a rejection (a scene draws
        v[draw(st.integers(0, 2))] = draw(st.sampled_from([1.0, -1.0]))  # dozens; they compound)
    return (v / np.linalg.norm(v)).astype(F32)


#: Small framebuffer sizes ``(width, height)``: odd, even, non-square, power-of-two.
image_sizes = st.sampled_from([(16, 16), (17, 11), (24, 13), (32, 16), (9, 20), (31, 31)])

#: Fixed-point grids: 1 = any sub-pixel position; 128 = half pixels, so that pixel centres
#: fall exactly on edges often and the tie rule is exercised; 256 = pixel corners.
grids = st.sampled_from([1, 1, 16, 128, 128, 256])


def _orient2(ax, ay, bx, by, cx, cy) -> int:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@st.composite
def fixed_point_triangles(draw, width: int, height: int, grid: int | None = None, margin_px: int = 4,
                          min_area2: int = 1, centres: bool | None = None) -> np.ndarray:
    """A non-degenerate triangle, ``(3, 2) int64`` fixed-point ``(x, y)`` in image orientation.

    Corners lie on multiples of ``grid`` steps (drawn from :data:`grids` if ``None``), or on
    pixel centres when ``centres`` (drawn, one time in four, if ``None``: edges then pass
    through pixel centres), within ``margin_px`` pixels around the viewport (``0``: inside
    it); the doubled area is at least ``min_area2`` (in squared fixed-point steps). Either
    winding.
    """
    g = draw(grids) if grid is None else grid
    on_centres = draw(st.sampled_from([True, False, False, False])) if centres is None else centres
    if on_centres:
        px = [(draw(st.integers(-margin_px, width + margin_px - 1)), draw(st.integers(-margin_px, height + margin_px - 1)))
              for _ in range(3)]
        pts = [(x * ONE + ONE // 2, y * ONE + ONE // 2) for x, y in px]
    else:
        lo_x, hi_x = -margin_px * ONE // g, (width + margin_px) * ONE // g
        lo_y, hi_y = -margin_px * ONE // g, (height + margin_px) * ONE // g
        pts = [(draw(st.integers(lo_x, hi_x)) * g, draw(st.integers(lo_y, hi_y)) * g) for _ in range(3)]
    assume(abs(_orient2(*pts[0], *pts[1], *pts[2])) >= min_area2)
    return np.array(pts, dtype=np.int64)


@st.composite
def fans(draw, width: int, height: int, max_spokes: int = 7, grid: int | None = None,
         aligned: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A closed triangle fan around an inner vertex: ``(centre (2,), ring (n, 2))`` int64 fixed point.

    The ring's ``n`` (3..``max_spokes``) points go round the centre once, counter-clockwise
    in image orientation (each ``(centre, ring[i], ring[i+1])`` has positive doubled area in
    y-down coordinates, indices mod ``n``: back-facing in GL, so draw them with culling off
    or reversed), so the fan's union is a star-shaped polygon whose boundary is the ring.
    Corners lie on the ``grid``; when ``aligned`` (drawn if ``None``) the centre and the ring
    lie on pixel centres instead, so that the spokes pass through pixel centres (``gcd - 1``
    of them for a spoke of ``(p, q)`` pixels) and the tie rule decides them.
    """
    g = draw(grids) if grid is None else grid
    if draw(st.booleans()) if aligned is None else aligned:
        g = ONE
    cx = draw(st.integers(width * ONE // (4 * g), 3 * width * ONE // (4 * g))) * g
    cy = draw(st.integers(height * ONE // (4 * g), 3 * height * ONE // (4 * g))) * g
    if g == ONE:
        cx, cy = cx + ONE // 2, cy + ONE // 2
    n = draw(st.integers(3, max_spokes))
    # angular gaps with weights in [1, 1.9]: each gap is below half a turn even for n = 3
    gaps = np.array([draw(st.floats(1.0, 1.9)) for _ in range(n)])
    cuts = np.concatenate([[0.0], np.cumsum(gaps)[:-1]]) / gaps.sum()
    start = draw(st.floats(0.0, 2 * math.pi))
    r_max = 0.6 * max(width, height) * ONE
    ring = []
    for u in cuts:
        a = start + 2 * math.pi * float(u)
        r = draw(st.floats(0.15, 1.0)) * r_max
        ring.append((cx + round(r * math.cos(a) / g) * g, cy + round(r * math.sin(a) / g) * g))
    ring = np.array(ring, dtype=np.int64)
    # after rounding: every spoke triangle positively oriented and the ring turns exactly once
    turn = 0.0
    for i in range(n):
        (px, py), (qx, qy) = ring[i], ring[(i + 1) % n]
        assume(_orient2(cx, cy, int(px), int(py), int(qx), int(qy)) > 0)
        turn += math.atan2((px - cx) * (qy - cy) - (py - cy) * (qx - cx), (px - cx) * (qx - cx) + (py - cy) * (qy - cy))
    assume(abs(turn - 2 * math.pi) < 1e-6)
    return np.array([cx, cy], dtype=np.int64), ring


@st.composite
def edge_pairs(draw, width: int, height: int, grid: int | None = None, aligned: bool | None = None) -> np.ndarray:
    """Two triangles sharing an edge, ``(2, 3, 2) int64`` fixed point: ``(a, b, c)`` and ``(b, a, d)``.

    ``c`` and ``d`` lie strictly on opposite sides of the line ``ab``, so both triangles have
    the same winding and their union is a quadrilateral (convex or not) bounded by the four
    outer edges. When ``aligned`` (drawn if ``None``), ``a`` is a pixel centre and
    ``b = a + m (p, q)`` pixels with ``m >= 2``: the shared edge passes through ``m - 1`` or
    more pixel centres, which the tie rule must give to exactly one of the two.
    """
    g = draw(grids) if grid is None else grid
    t = draw(fixed_point_triangles(width, height, grid=g))
    a, b, c = (tuple(int(v) for v in p) for p in t)
    if draw(st.booleans()) if aligned is None else aligned:
        a = (draw(st.integers(0, width - 1)) * ONE + ONE // 2, draw(st.integers(0, height - 1)) * ONE + ONE // 2)
        p, q = draw(st.integers(-3, 3)), draw(st.integers(-3, 3))
        assume((p, q) != (0, 0))
        m = draw(st.integers(2, max(2, max(width, height) // max(abs(p), abs(q)))))
        b = (a[0] + m * p * ONE, a[1] + m * q * ONE)
    d = tuple(int(v) for v in draw(fixed_point_triangles(width, height, grid=g))[0])
    assume(_orient2(*a, *b, *c) * _orient2(*a, *b, *d) < 0)
    return np.array([[a, b, c], [b, a, d]], dtype=np.int64)


@st.composite
def ndc_triangles(draw, width: int, height: int, grid: int | None = None, z=None) -> np.ndarray:
    """A triangle of :func:`fixed_point_triangles` as ``(3, 3) float32`` NDC positions.

    ``z`` (NDC depth of each corner) is drawn from ``[-0.99, 0.99]`` unless given.
    """
    fix = draw(fixed_point_triangles(width, height, grid=grid))
    xy = fixed_to_ndc(fix[:, 0], fix[:, 1], width, height)
    zs = [draw(st.floats(-0.99, 0.99)) for _ in range(3)] if z is None else list(z)
    return np.concatenate([xy, np.array(zs, F32)[:, None]], axis=1).astype(F32)


@st.composite
def meshes(draw, min_triangles: int = 1, max_triangles: int = 8, indexed: bool | None = None,
           extent: float = 1.0) -> SimpleMeshData:
    """A random :class:`~softraster.SimpleMeshData`: soup or indexed, positions in ``[-extent, extent]``.

    Colours in ``[0, 1]``, unit normals. Indexed meshes reuse vertices (a pool smaller than
    three per triangle), as real meshes do.
    """
    is_indexed = draw(st.booleans()) if indexed is None else indexed
    t = draw(st.integers(min_triangles, max_triangles))
    coord = st.floats(-extent, extent, allow_nan=False, width=32)
    n_vert = draw(st.integers(3, max(3, 2 * t))) if is_indexed else 3 * t
    pos = np.array([[draw(coord) for _ in range(3)] for _ in range(n_vert)], F32)
    col = np.array([[draw(st.floats(0.0, 1.0, width=32)) for _ in range(3)] for _ in range(n_vert)], F32)
    nrm = np.array([draw(unit_vectors()) for _ in range(n_vert)], F32)
    if not is_indexed:
        return SimpleMeshData(pos, col, nrm)
    idx = np.array([draw(st.integers(0, n_vert - 1)) for _ in range(3 * t)], np.uint32)
    return SimpleMeshData(pos, col, nrm, idx)


@st.composite
def orbit_cameras(draw, min_radius: float = 0.5, max_radius: float = 50.0) -> OrbitCamera:
    """An :class:`~softraster.OrbitCamera`: any ``phi``, ``theta`` in ``[-pi/2, pi/2]`` (the
    exercise clamps it there), radius in ``[min_radius, max_radius]``."""
    return OrbitCamera(
        phi=draw(angles),
        theta=draw(st.floats(-math.pi / 2, math.pi / 2)),
        radius=draw(st.floats(min_radius, max_radius)),
    )


@st.composite
def directional_lights(draw) -> DirectionalLight:
    """A :class:`~softraster.DirectionalLight` with colours in ``[0, 1]``."""
    colour = st.floats(0.0, 1.0)
    return DirectionalLight(
        direction=draw(unit_vectors()),
        diffuse=tuple(draw(colour) for _ in range(3)),
        ambient=tuple(draw(colour) for _ in range(3)),
    )


@st.composite
def scenes(draw, max_draws: int = 3, max_triangles: int = 8, sizes=image_sizes) -> Scene:
    """A small random :class:`~softraster.Scene`: meshes near the origin under random model
    transforms, seen by a random orbit camera with the default projection, random GL state."""
    width, height = draw(sizes)
    n = draw(st.integers(1, max_draws))
    draws = [
        Draw(draw(meshes(max_triangles=max_triangles)), draw(affine_transforms(max_translation=1.0)),
             draw(st.sampled_from(["lit", "normals"])))
        for _ in range(n)
    ]
    return Scene(
        draws, width=width, height=height, camera=draw(orbit_cameras(min_radius=2.0, max_radius=15.0)),
        light=draw(directional_lights()),
        clear_color=tuple(draw(st.floats(0.0, 1.0)) for _ in range(3)),
        depth_test=draw(st.booleans()), cull_back_faces=draw(st.booleans()), srgb=draw(st.booleans()),
    )
