"""Meshes: the course's ``SimpleMeshData``, ``make_cylinder`` and soup/indexed conversions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import vmlib
from .errors import LimitError

F32 = np.float32

#: Largest mesh the loaders accept, checked from a file's header before anything is read:
#: stored vertices, and triangles (indices / 3, or a PLY's faces). A soup of MAX_TRIANGLES
#: triangles holds 3 x 2**25 vertices of 36 bytes, about 3.4 GiB: beyond that a render is
#: out of memory on most machines, and the error should come before the allocation.
MAX_VERTICES = 1 << 25
MAX_TRIANGLES = 1 << 25
#: Largest ``make_cylinder`` subdivision count: 786,432 vertices; a million would take 2 GiB.
MAX_CYLINDER_SUBDIVS = 1 << 16


def check_mesh_size(name: str, vertices: int, triangles: int, what: str = "triangles") -> None:
    """Raise :class:`~softraster.errors.LimitError` if a mesh would exceed the limits.

    ``name`` is the file (or function) to name in the message; ``what`` what the triangle
    count counts (a PLY's ``"faces"``).
    """
    for count, limit, noun in ((vertices, MAX_VERTICES, "vertices"), (triangles, MAX_TRIANGLES, what)):
        if count > limit:
            raise LimitError(f"{name}: {count:,} {noun}, more than the {limit:,} softraster accepts in one mesh")


@dataclass(frozen=True, eq=False)
class SimpleMeshData:
    """Per-vertex positions, colours and normals, optionally with an index buffer.

    Parameters
    ----------
    positions, colors, normals : (N, 3) float32
        Object-space data; converted to C-contiguous ``float32`` on construction.
    indices : (I,) uint32 or None
        ``None``: a triangle soup (every 3 vertices form a triangle, ``N % 3 == 0``).
        Otherwise ``I % 3 == 0`` and every index ``< N``: drawn with ``glDrawElements``.

    Non-finite positions are allowed (the pipeline drops their triangles, as GL may); every
    structural error raises ``ValueError`` naming the field.
    """

    positions: np.ndarray
    colors: np.ndarray
    normals: np.ndarray
    indices: np.ndarray | None = None

    def __post_init__(self):
        n = None
        for name in ("positions", "colors", "normals"):
            a = np.ascontiguousarray(np.asarray(getattr(self, name)), dtype=F32)
            if a.ndim != 2 or a.shape[1] != 3:
                raise ValueError(f"SimpleMeshData.{name}: expected shape (N, 3), got {a.shape}")
            if n is not None and a.shape[0] != n:
                raise ValueError(f"SimpleMeshData.{name}: {a.shape[0]} rows, but positions has {n}")
            n = a.shape[0]
            object.__setattr__(self, name, a)
        if self.indices is None:
            if n % 3:
                raise ValueError(f"SimpleMeshData: a triangle soup needs a multiple of 3 vertices, got {n}")
            return
        idx = np.asarray(self.indices)
        if idx.ndim != 1:
            raise ValueError(f"SimpleMeshData.indices: expected shape (I,), got {idx.shape}")
        if idx.size and (not np.issubdtype(idx.dtype, np.integer) or idx.min() < 0):
            raise ValueError(f"SimpleMeshData.indices: expected non-negative integers, got dtype {idx.dtype}")
        if idx.size % 3:
            raise ValueError(f"SimpleMeshData.indices: count {idx.size} is not a multiple of 3")
        if idx.size and int(idx.max()) >= n:
            bad = int(np.argmax(idx >= n))
            raise ValueError(f"SimpleMeshData.indices[{bad}] = {int(idx[bad])} >= vertex count {n}")
        object.__setattr__(self, "indices", np.ascontiguousarray(idx, dtype=np.uint32))

    @property
    def is_indexed(self) -> bool:
        return self.indices is not None

    @property
    def vertex_count(self) -> int:
        """Number of stored vertices (``N``)."""
        return self.positions.shape[0]

    @property
    def triangle_count(self) -> int:
        return (self.indices.size if self.is_indexed else self.vertex_count) // 3

    def triangles(self) -> np.ndarray:
        """``(T, 3) int64`` vertex indices of each triangle (soup: ``0, 1, 2, 3, ...``)."""
        if self.is_indexed:
            return self.indices.reshape(-1, 3).astype(np.int64)
        return np.arange(self.vertex_count, dtype=np.int64).reshape(-1, 3)


def to_soup(mesh: SimpleMeshData) -> SimpleMeshData:
    """The triangle soup of ``mesh`` (what the course loader returns); soups pass through."""
    if not mesh.is_indexed:
        return mesh
    i = mesh.indices
    return SimpleMeshData(mesh.positions[i], mesh.colors[i], mesh.normals[i])


def to_indexed(mesh: SimpleMeshData) -> SimpleMeshData:
    """An indexed mesh with bit-identical vertices merged, in order of first use.

    Drawing the result gives the same triangles, with the same attributes, as ``mesh``.
    """
    soup = to_soup(mesh)
    rows = np.concatenate([soup.positions, soup.colors, soup.normals], axis=1)
    # compare bit patterns, so -0.0 and 0.0 (or two NaNs) are merged only if identical
    keys = np.ascontiguousarray(rows).view(np.dtype((np.void, rows.dtype.itemsize * 9))).ravel()
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # unique rows, in order of first occurrence
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    keep = first[order]
    return SimpleMeshData(
        soup.positions[keep], soup.colors[keep], soup.normals[keep], rank[inverse.ravel()].astype(np.uint32)
    )


def concatenate(a: SimpleMeshData, b: SimpleMeshData) -> SimpleMeshData:
    """``a`` followed by ``b`` (the course's ``concatenate``).

    Two indexed meshes stay indexed (``b``'s indices offset by ``a``'s vertex count);
    otherwise the result is the soup of both.
    """
    if a.is_indexed and b.is_indexed:
        idx = np.concatenate([a.indices, b.indices.astype(np.uint64) + a.vertex_count])
        if idx.size and idx.max() > np.iinfo(np.uint32).max:
            raise ValueError("concatenate: the combined mesh has more vertices than uint32 indices can address")
        parts = (a, b)
    else:
        a, b = to_soup(a), to_soup(b)
        idx, parts = None, (a, b)
    return SimpleMeshData(
        np.concatenate([p.positions for p in parts]),
        np.concatenate([p.colors for p in parts]),
        np.concatenate([p.normals for p in parts]),
        None if idx is None else idx.astype(np.uint32),
    )


def make_cylinder(capped: bool = True, subdivs: int = 16, color=(1.0, 1.0, 1.0), pre_transform=None) -> SimpleMeshData:
    """The course's cylinder as a triangle soup.

    The base cylinder runs along +x from x=0 to x=1 with radius 1; segment ``i`` spans the
    angles ``2 pi i/n .. 2 pi (i+1)/n`` with points ``(x, cos a, sin a)``. Shell triangles
    ``(0,prev) (0,cur) (1,prev)`` and ``(0,cur) (1,cur) (1,prev)``, caps as fans from
    ``(0,0,0)`` and ``(1,0,0)``: all counter-clockwise seen from outside. Normals are
    ``(0, y, z)`` on the shell and ``-x`` / ``+x`` on the caps.

    Positions go through ``pre_transform`` (``(4, 4)``, default identity) with a divide by w;
    normals through its normal matrix, computed once, then renormalised to unit length.
    Returns ``6n`` vertices (``12n`` when capped).
    """
    if isinstance(subdivs, bool) or not isinstance(subdivs, (int, np.integer)) or subdivs < 3:
        raise ValueError(f"make_cylinder: subdivs must be an integer >= 3, got {subdivs!r}")
    if subdivs > MAX_CYLINDER_SUBDIVS:
        raise LimitError(f"make_cylinder: subdivs = {subdivs:,} is more than the {MAX_CYLINDER_SUBDIVS:,} allowed")
    col = np.asarray(color, dtype=F32)
    if col.shape != (3,):
        raise ValueError(f"make_cylinder: color must be 3 numbers, got {color!r}")
    xform = vmlib.identity() if pre_transform is None else np.asarray(pre_transform, dtype=F32)
    if xform.shape != (4, 4):
        raise ValueError(f"make_cylinder: pre_transform must be (4, 4), got {xform.shape}")
    n_mat = vmlib.normal_matrix(xform)  # once, not per normal

    n = int(subdivs)
    # the course computes each angle in float: (i+1)/n * 2 pi
    ang = np.arange(n + 1, dtype=F32) / F32(n) * F32(2.0 * np.pi)
    cy, sz = np.cos(ang), np.sin(ang)
    prev, cur = np.arange(n), np.arange(1, n + 1)
    zero, one = np.zeros(n, F32), np.ones(n, F32)

    def ring(x, k):  # (n, 3) points on the circle at x, angles index k
        return np.stack([x, cy[k], sz[k]], axis=1)

    def ring_normal(k):
        return np.stack([zero, cy[k], sz[k]], axis=1)

    shell_p = [ring(zero, prev), ring(zero, cur), ring(one, prev), ring(zero, cur), ring(one, cur), ring(one, prev)]
    shell_n = [ring_normal(prev), ring_normal(cur), ring_normal(prev), ring_normal(cur), ring_normal(cur), ring_normal(prev)]
    pos = [np.stack(shell_p, axis=1).reshape(-1, 3)]
    nrm = [np.stack(shell_n, axis=1).reshape(-1, 3)]
    if capped:
        centre0, centre1 = np.stack([zero, zero, zero], 1), np.stack([one, zero, zero], 1)
        minus_x = np.tile(np.array([-1, 0, 0], F32), (3 * n, 1))
        plus_x = np.tile(np.array([1, 0, 0], F32), (3 * n, 1))
        pos.append(np.stack([centre0, ring(zero, cur), ring(zero, prev)], axis=1).reshape(-1, 3))
        nrm.append(minus_x)
        pos.append(np.stack([centre1, ring(one, prev), ring(one, cur)], axis=1).reshape(-1, 3))
        nrm.append(plus_x)
    pos_obj = np.concatenate(pos).astype(F32)
    nrm_obj = np.concatenate(nrm).astype(F32)

    pos_h = np.concatenate([pos_obj, np.ones((len(pos_obj), 1), F32)], axis=1) @ xform.T
    positions = pos_h[:, :3] / pos_h[:, 3:4]
    normals = nrm_obj @ n_mat.T
    normals /= np.sqrt(np.sum(normals * normals, axis=1, keepdims=True))
    colors = np.broadcast_to(col, positions.shape)
    return SimpleMeshData(positions, colors, normals)
