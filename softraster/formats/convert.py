"""PLY -> ``.comp3811bin``: the converter behind ``softraster convert``.

The steps, in this order (all arithmetic in ``float64``, rounded to ``float32`` once at the end):

1. read the PLY (:func:`~softraster.formats.ply.read_ply`); polygons become triangle fans;
2. drop vertices that no triangle uses (they can never be drawn, and they have no
   neighbourhood to give them a normal); the bounding box is that of the used vertices;
3. transform positions: **centre** (subtract the bounding-box centre), then **scale**
   (uniformly, so the largest bounding-box extent becomes ``scale_to``), then **rotate**
   about x, then y, then z (``R = Rz @ Ry @ Rx``, vmlib's right-handed conventions);
   so ``p' = R @ (s * (p - c))``;
4. normals: either ``"area"``, area-weighted vertex normals recomputed from the transformed
   (float32-rounded) triangles, or ``"file"``, the file's normals through the normal matrix
   of step 3 (``R``: the uniform scale only changes their length); both renormalised;
5. colours: a uniform colour if given, else the file's colours, else ``(1, 1, 1)``;
6. optionally reorder for the GPU: ``meshoptimizer.optimize_vertex_cache`` (triangle order
   for the post-transform cache), then ``optimize_vertex_fetch_remap`` (vertices in order of
   first use, for the pre-transform fetch), applied to indices and every attribute.

A used vertex whose area-weighted normal sum is exactly zero (all its triangles have zero
area, or their normals cancel) has no defined normal: :class:`MeshFormatError` names it rather
than inventing one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import meshoptimizer
import numpy as np

from ..errors import MeshFormatError
from ..mesh import SimpleMeshData
from .ply import PlyMesh, read_ply

NORMAL_MODES = ("area", "file")
CACHE_SIZES = (16, 32)


@dataclass(frozen=True)
class ConvertOptions:
    """What :func:`convert_mesh` does; ``None`` / zero means "leave as is".

    Attributes
    ----------
    center : bool
        Move the bounding-box centre to the origin.
    scale_to : float or None
        Uniform scale so that the largest bounding-box extent equals this (> 0).
    rotate_deg : (3,) float
        Rotations about x, y, z in degrees, applied in that order after centre and scale.
    color : (3,) float or None
        A uniform colour; ``None``: the file's colours, or white if it has none.
    normals : {"area", "file"} or None
        ``None``: the file's normals if it has them, else ``"area"``.
    optimize : bool
        Reorder triangles and vertices for the vertex caches (meshoptimizer).
    """

    center: bool = False
    scale_to: float | None = None
    rotate_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    color: tuple[float, float, float] | None = None
    normals: str | None = None
    optimize: bool = False


@dataclass
class ConvertReport:
    """What the conversion did, for the CLI to print."""

    vertices: int
    triangles: int
    dropped_vertices: int
    normals: str
    colors: str
    acmr_before: dict[int, float] = field(default_factory=dict)
    acmr_after: dict[int, float] | None = None


def convert_ply(path, options: ConvertOptions) -> tuple[SimpleMeshData, ConvertReport]:
    """Read the PLY at ``path`` and convert it with ``options``; see :func:`convert_mesh`."""
    return convert_mesh(read_ply(path), options, source=str(path))


def convert_mesh(ply: PlyMesh, options: ConvertOptions, source: str = "mesh") -> tuple[SimpleMeshData, ConvertReport]:
    """Apply the module's steps 2-6 to ``ply``.

    Returns
    -------
    mesh : SimpleMeshData
        Indexed: ``positions, colors, normals : (V, 3) float32``, ``indices : (3T,) uint32``.
    report : ConvertReport

    Raises
    ------
    MeshFormatError
        No triangles, a zero bounding box with ``scale_to``, a missing or zero file normal
        with ``normals="file"``, or a vertex without a defined area-weighted normal.
    ValueError
        Bad options (non-positive ``scale_to``, unknown normal mode, non-finite numbers).
    """
    _check_options(options)
    if len(ply.triangles) == 0:
        raise MeshFormatError(f"{source}: face: no triangles to convert")
    if len(ply.triangles) * 3 > 2**31 - 1:  # meshoptimizer's Python wrapper passes C ints
        raise MeshFormatError(f"{source}: face: {len(ply.triangles)} triangles is more than this converter handles")

    used, tri = _compact(ply.triangles, len(ply.positions))
    pos = ply.positions[used]

    lo, hi = pos.min(axis=0), pos.max(axis=0)
    centre = (lo + hi) / 2 if options.center else np.zeros(3)
    scale = 1.0
    if options.scale_to is not None:
        extent = float((hi - lo).max())
        if extent == 0:
            raise MeshFormatError(f"{source}: vertex: bounding box has zero extent, cannot scale to {options.scale_to}")
        scale = options.scale_to / extent
    rot = rotation_xyz(*options.rotate_deg)
    positions = _rotate(rot, (pos - centre) * scale).astype(np.float32)

    mode = options.normals or ("file" if ply.normals is not None else "area")
    if mode == "area":
        normals = area_weighted_normals(positions.astype(np.float64), tri, source)
    else:
        if ply.normals is None:
            raise MeshFormatError(f"{source}: vertex: --normals file, but the file has no nx, ny, nz")
        normals = _unit_rows(_rotate(rot, ply.normals[used]), source, "file normal")

    if options.color is not None:
        colors, color_source = np.broadcast_to(np.asarray(options.color, np.float64), positions.shape), "uniform"
    elif ply.colors is not None:
        colors, color_source = ply.colors[used], "file"
    else:
        colors, color_source = np.ones(positions.shape), "white"

    indices = tri.reshape(-1).astype(np.uint32)
    report = ConvertReport(
        vertices=len(positions),
        triangles=len(tri),
        dropped_vertices=len(ply.positions) - len(used),
        normals=mode,
        colors=color_source,
        acmr_before={k: acmr(indices, k) for k in CACHE_SIZES},
    )
    attrs = [positions, np.asarray(colors, np.float32), normals.astype(np.float32)]
    if options.optimize:
        indices, attrs = optimize(indices, attrs)
        report.acmr_after = {k: acmr(indices, k) for k in CACHE_SIZES}
    return SimpleMeshData(*attrs, indices), report


def rotation_xyz(rx: float, ry: float, rz: float) -> np.ndarray:
    """``Rz @ Ry @ Rx`` for angles in degrees, ``(3, 3) float64`` (x applied first).

    Same layout as vmlib's ``make_rotation_*``. Multiples of 90 degrees use exact cosines and
    sines (``sin(pi)`` is ``1.2e-16`` in floating point), so a 180-degree turn is an exact
    mirror pair of axes and the output does not depend on the platform's ``sin``.
    """
    cx, sx = _cos_sin(rx)
    cy, sy = _cos_sin(ry)
    cz, sz = _cos_sin(rz)
    mx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]], dtype=np.float64)
    my = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]], dtype=np.float64)
    mz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]], dtype=np.float64)
    return mz @ my @ mx


def area_weighted_normals(positions: np.ndarray, triangles: np.ndarray, source: str = "mesh") -> np.ndarray:
    """Unit vertex normals, each the normalised sum of its triangles' area vectors.

    Parameters
    ----------
    positions : (V, 3) float64
    triangles : (T, 3) int64
        Counter-clockwise seen from outside; every vertex used at least once.

    Returns
    -------
    (V, 3) float64
        ``normalize(sum over incident triangles of (b - a) x (c - a))``: the cross product is
        twice the area times the unit normal, so each triangle weighs by its area.

    Raises
    ------
    MeshFormatError
        A vertex whose sum is zero (no incident area, or exactly cancelling normals).
    """
    a, b, c = (positions[triangles[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)
    v = len(positions)
    # bincount sums in index order: deterministic, and much faster than np.add.at
    corners = triangles.reshape(-1)
    summed = np.stack(
        [np.bincount(corners, weights=np.repeat(face[:, k], 3), minlength=v) for k in range(3)], axis=1
    )
    return _unit_rows(summed, source, "area-weighted normal")


def optimize(indices: np.ndarray, attrs: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Reorder for the post-transform cache, then for vertex fetch (meshoptimizer).

    Parameters
    ----------
    indices : (I,) uint32
        Every vertex ``0 .. V-1`` used at least once.
    attrs : list of (V, 3) float32

    Returns
    -------
    indices : (I,) uint32
        Same triangles (same winding), in cache-friendly order, renumbered.
    attrs : list of (V, 3) float32
        Vertices in order of first use by the new indices.
    """
    v = len(attrs[0])
    idx = np.ascontiguousarray(indices, dtype=np.uint32)
    cached = np.empty_like(idx)
    meshoptimizer.optimize_vertex_cache(cached, idx, int(idx.size), int(v))
    remap = np.empty(v, dtype=np.uint32)
    unique = meshoptimizer.optimize_vertex_fetch_remap(remap, cached, int(idx.size), int(v))
    # every vertex is used, so remap must be a permutation; check it (the wrapper is ctypes)
    if unique != v or not np.array_equal(np.sort(remap), np.arange(v, dtype=np.uint32)):
        raise RuntimeError(f"meshoptimizer returned a vertex remap that is not a permutation of {v} vertices")
    new_attrs = []
    for a in attrs:
        out = np.empty_like(a)
        out[remap] = a  # old vertex k goes to slot remap[k]
        new_attrs.append(out)
    return remap[cached], new_attrs


def acmr(indices: np.ndarray, cache_size: int) -> float:
    """Average cache miss ratio: misses per triangle in a FIFO cache of ``cache_size`` entries.

    Parameters
    ----------
    indices : (I,) integer
        Triangle list, ``I % 3 == 0``.

    Returns
    -------
    float
        Between 0.5 (a long strip-like ideal) and 3 (no reuse); 0 for no triangles.

    Notes
    -----
    A vertex pushed on the m-th miss is still cached while fewer than ``cache_size`` later
    misses have pushed newer vertices, so the FIFO needs only each vertex's miss stamp. A plain
    loop (about 0.1 s per million indices).
    """
    if len(indices) == 0:
        return 0.0
    stamp = [-(cache_size + 1)] * (int(np.max(indices)) + 1)
    misses = 0
    for v in np.asarray(indices).tolist():
        if misses - stamp[v] >= cache_size:
            misses += 1
            stamp[v] = misses
    return misses / (len(indices) // 3)


def _rotate(rot: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``p @ rot.T`` for ``(N, 3) float64`` rows, as elementwise operations in a fixed order:
    a BLAS matmul may fuse multiply-adds on one CPU and not on another, and the asset must
    rebuild to the same bytes everywhere."""
    return p[:, 0:1] * rot[:, 0] + p[:, 1:2] * rot[:, 1] + p[:, 2:3] * rot[:, 2]


def _compact(triangles: np.ndarray, vertex_count: int) -> tuple[np.ndarray, np.ndarray]:
    """``(used, tri)``: indices of the used vertices (ascending), and triangles renumbered."""
    used_mask = np.zeros(vertex_count, dtype=bool)
    used_mask[triangles.reshape(-1)] = True
    used = np.flatnonzero(used_mask)
    new_index = np.cumsum(used_mask) - 1  # order-preserving renumbering
    return used, new_index[triangles]


def _unit_rows(a: np.ndarray, source: str, what: str) -> np.ndarray:
    length = np.sqrt(np.sum(a * a, axis=1))
    bad = ~(length > 0) | ~np.isfinite(length)
    if bad.any():
        k = int(np.argmax(bad))
        raise MeshFormatError(
            f"{source}: vertex {k}: {what} is {a[k].tolist()}, cannot normalise "
            f"({int(bad.sum())} such vertices; vertex numbers after dropping unused vertices)"
        )
    return a / length[:, None]


def _cos_sin(degrees: float) -> tuple[float, float]:
    quarter = degrees / 90.0
    if quarter == int(quarter):
        return [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)][int(quarter) % 4]
    rad = np.radians(degrees)
    return float(np.cos(rad)), float(np.sin(rad))


def _check_options(o: ConvertOptions) -> None:
    if o.scale_to is not None and not (np.isfinite(o.scale_to) and o.scale_to > 0):
        raise ValueError(f"scale_to must be a finite number > 0, got {o.scale_to!r}")
    if len(o.rotate_deg) != 3 or not np.all(np.isfinite(o.rotate_deg)):
        raise ValueError(f"rotate_deg must be 3 finite angles, got {o.rotate_deg!r}")
    if o.color is not None and (len(o.color) != 3 or not np.all(np.isfinite(o.color))):
        raise ValueError(f"color must be 3 finite numbers, got {o.color!r}")
    if o.normals is not None and o.normals not in NORMAL_MODES:
        raise ValueError(f"normals must be one of {NORMAL_MODES}, got {o.normals!r}")
