"""PLY import (ASCII or binary, via ``plyfile``), for the converter.

What is read: ``vertex`` with ``x, y, z`` (required), ``nx, ny, nz`` and ``red, green, blue``
(optional, all three or none); ``face`` with a list property ``vertex_indices`` (or
``vertex_index``). Polygons are triangulated as fans ``(v0, v1, v2), (v0, v2, v3), ...``,
which keeps their winding. Everything else in the file is ignored.

OBJ is not read: the light OBJ readers on PyPI are unmaintained (``pywavefront``,
``tinyobjloader``'s PyPI release) and the maintained ones (``trimesh``, ``open3d``) are far
heavier than this project's need.
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import plyfile

from ..errors import MeshFormatError
from ..fileio import open_input
from ..mesh import check_mesh_size

_FACE_PROPERTIES = ("vertex_indices", "vertex_index")
_MAX_HEADER = 1 << 20  # bytes; real headers are a few hundred
_TYPE_SIZES = {
    b"char": 1, b"int8": 1, b"uchar": 1, b"uint8": 1, b"short": 2, b"int16": 2, b"ushort": 2,
    b"uint16": 2, b"int": 4, b"int32": 4, b"uint": 4, b"uint32": 4, b"float": 4, b"float32": 4,
    b"double": 8, b"float64": 8,
}


@dataclass(frozen=True, eq=False)
class PlyMesh:
    """A mesh as a PLY file stores it, before any conversion.

    Attributes
    ----------
    positions : (V, 3) float64
        Exactly the file's values (float32 and float64 both convert exactly).
    triangles : (T, 3) int64
        Vertex indices, each in ``[0, V)``; polygons already split into fans.
    normals : (V, 3) float64 or None
        The file's ``nx, ny, nz``, if it has them (not renormalised).
    colors : (V, 3) float64 or None
        The file's ``red, green, blue`` in ``[0, 1]``: integer channels are divided by their
        type's maximum (255 for ``uchar``), float channels are taken as they are.
    """

    positions: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None


def read_ply(path) -> PlyMesh:
    """Read the triangles of a PLY file.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    PlyMesh

    Raises
    ------
    MeshFormatError
        The file is not a readable PLY, lacks ``vertex`` x/y/z or a ``face`` index list, has
        a header count that is not a whole number or needs more bytes than the file has, has
        a non-finite value, a face with fewer than 3 vertices or an index out of range. The
        message names the file, the element/property and the first bad value.
    LimitError
        More vertices or faces than :data:`~softraster.mesh.MAX_VERTICES` /
        :data:`~softraster.mesh.MAX_TRIANGLES` (checked from the header, before reading).
    PathError
        Not a regular file (a FIFO, a folder), or a path no file can have.
    OSError
        The file cannot be opened.
    """
    path = Path(path)
    with open_input(path, "PLY file") as f:
        # plyfile allocates every element up front: no huge counts in a tiny file
        face_list = _check_header(path, os.fstat(f.fileno()).st_size, f.read(_MAX_HEADER))
        ply = _parse(path, f, face_list)

    vertex = _element(ply, path, "vertex")
    positions = _vec3(path, vertex, ("x", "y", "z"), required=True)
    normals = _vec3(path, vertex, ("nx", "ny", "nz"), required=False)
    colors = _colors(path, vertex)
    triangles = _triangles(path, _element(ply, path, "face"), len(positions))
    return PlyMesh(positions, triangles, normals, colors)


def _parse(path: Path, f, face_list: str | None):
    """plyfile's parse of the open file ``f``, its errors as :class:`MeshFormatError`.

    ``face_list`` (binary files with a face index list) first asks plyfile to read every face
    as a triangle, then as a quad: a memory map and one comparison instead of a Python loop
    over the rows; a file with other polygons, or a mix, is read again row by row.
    """
    attempts = [{"face": {face_list: n}} for n in (3, 4)] if face_list else []
    for attempt in attempts + [{}]:
        f.seek(0)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # loadtxt's "input contained no data", and the like
                return plyfile.PlyData.read(f, known_list_len=attempt)
        except plyfile.PlyElementParseError as exc:
            if attempt:  # not all of that length (or not that many bytes): the next reader
                continue
            raise MeshFormatError(f"{path}: not a readable PLY file: {type(exc).__name__}: {exc}") from None
        except (plyfile.PlyParseError, ValueError, TypeError, IndexError, KeyError, EOFError, OverflowError,
                MemoryError, UnicodeDecodeError) as exc:  # fmt: skip
            # plyfile reports truncation and bad tokens with several exception types
            raise MeshFormatError(f"{path}: not a readable PLY file: {type(exc).__name__}: {exc}") from None


def _check_header(path: Path, size: int, head: bytes) -> str | None:
    """Check the header's element counts against the limits and the file's ``size``.

    Every ``element`` line needs a count of decimal digits. Each binary row needs at least
    its scalar sizes plus its list-length sizes, each ASCII row a one-character token and a
    separator per property; a face's index list holds at least 3 indices (fewer is an error
    anyway), so a file cannot claim more faces than its bytes could hold as triangles.
    Files plyfile would reject anyway (no ``ply`` line, no ``end_header``) are left to
    plyfile's message.

    Returns the name of a binary file's face index list (``None`` for ASCII, or no face list).
    """
    end = re.search(rb"^end_header[ \t]*\r?\n", head, re.MULTILINE)
    if not head.startswith(b"ply") or end is None:
        if head.startswith(b"ply") and size > _MAX_HEADER:
            raise MeshFormatError(f"{path}: header: no end_header in the first {_MAX_HEADER} bytes")
        return None
    ascii_ = re.search(rb"^format[ \t]+ascii", head[: end.start()], re.MULTILINE) is not None
    elements = []  # [name, count, least bytes per row, face index list or None]
    for words in (line.split() for line in head[: end.start()].splitlines()):
        if words[:1] == [b"element"]:
            if len(words) != 3 or not words[2].isdigit() or not words[2].isascii():
                shown = b" ".join(words).decode("ascii", "replace")[:80]
                raise MeshFormatError(f"{path}: header: {shown!r}: expected 'element NAME COUNT' with COUNT a whole number")
            elements.append([words[1].decode("ascii", "replace"), int(words[2]), 0, None])
        elif words[:1] == [b"property"] and len(words) >= 3 and elements:
            row = elements[-1]
            is_list = words[1] == b"list" and len(words) >= 5
            least_items = 3 if is_list and row[0] == "face" and words[-1].decode("ascii", "replace") in _FACE_PROPERTIES else 0
            if is_list and least_items:
                row[3] = words[-1].decode("ascii")
            if ascii_:
                row[2] += 2 * (1 + least_items)
            elif is_list:
                row[2] += _TYPE_SIZES.get(words[2], 1) + least_items * _TYPE_SIZES.get(words[3], 1)
            else:
                row[2] += _TYPE_SIZES.get(words[1], 1)
    available = size - end.end()
    need = 0
    for name, count, row, prop in elements:
        need += count * max(row, 1)
        if need - 1 > available:  # ASCII: the last row may lack its newline
            raise MeshFormatError(
                f"{path}: element '{name}': the header claims {count} rows, which need at least "
                f"{count * max(row, 1)} bytes{' (a face holds at least 3 indices)' if prop else ''}; "
                f"the file has {available} after its header"
            )
    counts = {name: count for name, count, _, _ in elements}  # a file as large as its counts, but too large
    check_mesh_size(str(path), counts.get("vertex", 0), counts.get("face", 0), what="faces")
    face_list = next((prop for name, _, _, prop in elements if name == "face" and prop), None)
    return None if ascii_ else face_list


def _element(ply, path: Path, name: str):
    try:
        return ply[name]
    except KeyError:
        have = [e.name for e in ply.elements]
        raise MeshFormatError(f"{path}: no element '{name}' (the file has {have})") from None


def _names(element) -> set[str]:
    return {p.name for p in element.properties}


def _vec3(path: Path, vertex, props, required: bool) -> np.ndarray | None:
    have = _names(vertex) & set(props)
    if not have and not required:
        return None
    if have != set(props):
        missing = [p for p in props if p not in have]
        raise MeshFormatError(f"{path}: vertex: property {'/'.join(missing)} missing (need {', '.join(props)})")
    data = vertex.data
    if any(data.dtype[p].kind not in "fiu" or data.dtype[p].shape for p in props):
        raise MeshFormatError(f"{path}: vertex: {', '.join(props)} must be scalar numbers")
    a = np.stack([data[p].astype(np.float64) for p in props], axis=1).reshape(-1, 3)
    ok = np.isfinite(a).all(axis=1)
    if not ok.all():
        bad = int(np.argmax(~ok))
        raise MeshFormatError(f"{path}: vertex {bad}: {', '.join(props)} not finite: {a[bad].tolist()}")
    return a


def _colors(path: Path, vertex) -> np.ndarray | None:
    props = ("red", "green", "blue")
    a = _vec3(path, vertex, props, required=False)
    if a is None:
        return None
    dtype = vertex.data.dtype["red"]
    if dtype.kind in "iu":  # integer channels: full scale is the type's maximum
        a = a / float(np.iinfo(dtype).max)
    return a


def _triangles(path: Path, face, vertex_count: int) -> np.ndarray:
    prop = next((p for p in _FACE_PROPERTIES if p in _names(face)), None)
    if prop is None:
        raise MeshFormatError(f"{path}: face: no list property {' or '.join(_FACE_PROPERTIES)}")
    lists = face.data[prop]
    if lists.dtype != object and lists.ndim == 1:
        raise MeshFormatError(f"{path}: face: property {prop} is not a list")
    if len(lists) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if lists.ndim == 2:  # read as fixed-length lists (all triangles): no per-row work
        counts = np.full(len(lists), lists.shape[1], dtype=np.int64)
        flat = lists.reshape(-1)
    else:
        counts = np.fromiter((len(f) for f in lists), dtype=np.int64, count=len(lists))
        if counts.min() < 3:
            bad = int(np.argmax(counts < 3))
            raise MeshFormatError(f"{path}: face {bad}: {prop} has {int(counts[bad])} vertices, a polygon needs >= 3")
        flat = np.concatenate(lists)
    if flat.dtype.kind not in "iu":
        raise MeshFormatError(f"{path}: face: {prop} must hold integers, got {flat.dtype}")
    flat = flat.astype(np.int64)
    out_of_range = (flat < 0) | (flat >= vertex_count)
    if out_of_range.any():
        k = int(np.argmax(out_of_range))
        bad_face = int(np.searchsorted(np.cumsum(counts), k, side="right"))
        raise MeshFormatError(
            f"{path}: face {bad_face}: {prop} holds {int(flat[k])}, outside [0, {vertex_count}) vertices"
        )
    # fan triangulation, vectorised: face f with k vertices starting at s gives k - 2
    # triangles (s, s+j, s+j+1), j = 1 .. k-2
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    per_face = counts - 2
    first = np.repeat(start, per_face)
    j = np.arange(int(per_face.sum())) - np.repeat(np.cumsum(per_face) - per_face, per_face) + 1
    return np.stack([flat[first], flat[first + j], flat[first + j + 1]], axis=1)
