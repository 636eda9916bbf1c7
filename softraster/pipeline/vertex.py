"""Stage 1: the vertex shader (``assets/shaders/default.vert``), and primitive assembly.

::

    gl_Position = uProjCameraWorld * vec4(iPosition, 1.0);
    v2fColor    = iColor;
    v2fNormal   = normalize(uNormalMatrix * iNormal);

All arithmetic is float32, in a fixed order (``((m0 x + m1 y) + m2 z) + m3``, no fused
multiply-add) so that every backend that follows the same order gets the same bits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

F32 = np.float32


@dataclass
class VertexOut:
    """Vertex-stage output of one draw.

    pos_clip : (V, 4) float32 -- gl_Position of every vertex
    colors, normals_obj : (V, 3) float32 -- the attributes v2fColor and v2fNormal come from
    normal_matrix : (3, 3) float32 -- uNormalMatrix

    The varyings are evaluated on demand (:meth:`varyings`) for the vertices that fragments
    or clipping need. A vertex shader is a pure function of its vertex, so this gives the
    same bits as running it on every vertex, at a fraction of the cost for a distant mesh.
    """

    pos_clip: np.ndarray
    colors: np.ndarray
    normals_obj: np.ndarray
    normal_matrix: np.ndarray

    def varyings(self, idx: np.ndarray) -> np.ndarray:
        """``(N, 6) float32`` ``(v2fColor, v2fNormal)`` of the vertices ``idx`` ((N,) int)."""
        return np.ascontiguousarray(self.varying_rows(idx).T)

    def varying_rows(self, idx: np.ndarray) -> np.ndarray:
        """:meth:`varyings` varying-major, ``(6, N) float32``: row k is varying k of every vertex
        (the layout the fragment stage reads: NumPy then loops along rows of N, not of 6)."""
        out = np.empty((6, idx.size), F32)
        out[:3] = np.take(self.colors, idx, axis=0).T  # (np.take: the rows colors[idx], several times faster)
        out[3:] = transform_normals(np.take(self.normals_obj, idx, axis=0), self.normal_matrix).T
        return out


def transform_positions(pos_obj: np.ndarray, proj_camera_world: np.ndarray, pos_columns=None) -> np.ndarray:
    """``(V, 3) float32`` object positions -> ``(V, 4) float32`` clip positions.

    The result is a transposed view of a ``(4, V)`` array: each clip coordinate is
    contiguous, which is how the next stages read them. ``pos_columns``: ``pos_obj.T`` as a
    contiguous ``(3, V)`` array, if the caller has it (a mesh drawn many times is transposed
    once: :func:`position_columns`).
    """
    x, y, z = position_columns(pos_obj) if pos_columns is None else pos_columns
    m = proj_camera_world
    rows = np.empty((4, pos_obj.shape[0]), dtype=F32)
    tmp = np.empty_like(x)
    with np.errstate(invalid="ignore", over="ignore"):  # inf * 0: clipping drops such triangles
        for r in range(4):  # ((m0 x + m1 y) + m2 z) + m3, in place; w = 1: m3 is added as is
            out = rows[r]
            np.multiply(x, m[r, 0], out=out)
            out += np.multiply(y, m[r, 1], out=tmp)
            out += np.multiply(z, m[r, 2], out=tmp)
            out += m[r, 3]
    return rows.T


def position_columns(pos_obj: np.ndarray) -> np.ndarray:
    """``(V, 3)`` positions -> ``(3, V) float32``, each coordinate contiguous."""
    return np.ascontiguousarray(pos_obj.T, dtype=F32)


def normalize_rows(v: np.ndarray) -> np.ndarray:
    """GLSL ``normalize`` of ``(N, 3) float32`` rows: ``v / sqrt(dot(v, v))``.

    A zero vector gives NaN, as GLSL leaves it undefined; the output stage turns NaN
    into 0.
    """
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    length = np.sqrt((x * x + y * y) + z * z)
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / length[:, None]


def transform_normals(normal_obj: np.ndarray, normal_matrix: np.ndarray) -> np.ndarray:
    """``normalize(uNormalMatrix * iNormal)`` for ``(V, 3) float32`` rows (the result a
    transposed view of ``(3, V)`` coordinate rows)."""
    x, y, z = normal_obj[:, 0], normal_obj[:, 1], normal_obj[:, 2]
    n = normal_matrix
    rows = np.empty((3, normal_obj.shape[0]), F32)  # coordinate-major: contiguous rows to write and normalize
    for r in range(3):
        rows[r] = (n[r, 0] * x + n[r, 1] * y) + n[r, 2] * z
    return normalize_rows(rows.T)


def run_vertex_stage(mesh, proj_camera_world: np.ndarray, normal_matrix: np.ndarray, pos_columns=None) -> VertexOut:
    """The vertex shader once per stored vertex of ``mesh`` (``pos_columns``: see
    :func:`transform_positions`).

    For an indexed mesh that is once per vertex however many triangles share it (the
    post-transform reuse the exercise measures); a soup runs it once per corner.
    """
    return VertexOut(transform_positions(mesh.positions, proj_camera_world, pos_columns), mesh.colors, mesh.normals,
                     normal_matrix)


def assemble_triangles(mesh) -> np.ndarray:
    """Primitive assembly for ``GL_TRIANGLES``: ``(T, 3) int64`` vertex indices."""
    return mesh.triangles()
