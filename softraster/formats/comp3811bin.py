"""The course's binary mesh format, ``.comp3811bin`` (``docs/SCENES.md``).

Layout, little-endian, no padding::

    magic      16 bytes   b"\\0COMP3811mesh00\\0"
    counts      8 bytes   uint32 V (vertices), uint32 I (indices)
    indices    4 I bytes  uint32
    positions 12 V bytes  float32 x, y, z
    colors    12 V bytes  float32 r, g, b
    normals   12 V bytes  float32 x, y, z
    (anything after that is ignored)

The course loader checks only the magic and short reads; this one also checks ``I % 3``, the
index range and that every attribute is finite, and raises
:class:`~softraster.errors.MeshFormatError` naming the file, the section and the value.
The file's size is compared with what its counts imply *before* any buffer is allocated, so a
header claiming ``V = 2**32 - 1`` in a tiny file costs nothing.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from ..errors import MeshFormatError
from ..fileio import atomic_output, open_input
from ..mesh import SimpleMeshData, check_mesh_size

#: The 16 magic bytes: the C string ``"\0COMP3811mesh00"`` with its terminating NUL.
MAGIC = b"\x00COMP3811mesh00\x00"
HEADER_SIZE = len(MAGIC) + 8  # magic, then uint32 V and uint32 I
_U32_MAX = 2**32 - 1
_ATTRIBUTES = ("positions", "colors", "normals")


def _section_sizes(v: int, i: int) -> list[tuple[str, int]]:
    """``(section, byte size)`` in file order, after the header (Python ints: no overflow)."""
    return [("indices", 4 * i)] + [(name, 12 * v) for name in _ATTRIBUTES]


def load_comp3811bin(path, indexed: bool = False) -> SimpleMeshData:
    """Read a ``.comp3811bin`` mesh.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    indexed : bool
        ``False`` (default): the triangle soup, as the course loader returns it (each index
        expanded into its vertex, ``I`` vertices). ``True``: the stored mesh unchanged,
        ``V`` vertices and ``indices : (I,) uint32``.

    Returns
    -------
    SimpleMeshData
        ``positions, colors, normals : (N, 3) float32``.

    Raises
    ------
    MeshFormatError
        Wrong magic, a file shorter than its counts imply, ``I % 3 != 0``, an index ``>= V``
        or a non-finite attribute; the message names the file, section and first bad value.
    LimitError
        More than :data:`~softraster.mesh.MAX_VERTICES` vertices or
        :data:`~softraster.mesh.MAX_TRIANGLES` triangles (from the header, before reading).
    PathError
        Not a regular file (a FIFO, a folder), or a path no file can have.
    OSError
        The file cannot be opened or read.
    """
    path = Path(path)
    with open_input(path, ".comp3811bin file") as f:
        size = os.fstat(f.fileno()).st_size
        header = f.read(HEADER_SIZE)
        if len(header) < len(MAGIC):
            raise MeshFormatError(f"{path}: magic: file is {size} bytes, shorter than the 16-byte magic")
        if header[: len(MAGIC)] != MAGIC:
            raise MeshFormatError(
                f"{path}: magic: expected bytes {MAGIC.hex(' ')}, got {header[:len(MAGIC)].hex(' ')}"
            )
        if len(header) < HEADER_SIZE:
            raise MeshFormatError(f"{path}: counts: file is {size} bytes, the header needs {HEADER_SIZE}")
        v, i = struct.unpack_from("<II", header, len(MAGIC))
        if i % 3:
            raise MeshFormatError(f"{path}: counts: index count I = {i} is not a multiple of 3")
        _check_size(path, size, v, i)  # before allocating: V and I may be up to 2**32 - 1
        check_mesh_size(str(path), v, i // 3)  # a file as large as its counts, but too large
        body = bytearray(size_of(v, i) - HEADER_SIZE)  # writable, so the arrays are too
        got = f.readinto(body)
        if got != len(body):  # the file shrank since os.stat
            raise MeshFormatError(f"{path}: file ended after {HEADER_SIZE + got} bytes, expected {size_of(v, i)}")

    arrays, offset = {}, 0
    for name, nbytes in _section_sizes(v, i):
        dtype = "<u4" if name == "indices" else "<f4"
        a = np.frombuffer(body, dtype=dtype, count=nbytes // 4, offset=offset)
        arrays[name] = a if name == "indices" else a.reshape(v, 3)
        offset += nbytes

    idx = arrays["indices"]
    # uint32 compared with V as uint64: 0xFFFFFFFF is 4294967295 here, never -1
    if i and int(idx.max()) >= v:
        bad = int(np.argmax(idx >= v))
        raise MeshFormatError(f"{path}: indices: indices[{bad}] = {int(idx[bad])} >= vertex count V = {v}")
    for name in _ATTRIBUTES:
        _check_finite(path, name, arrays[name])

    mesh = SimpleMeshData(arrays["positions"], arrays["colors"], arrays["normals"], idx)
    if indexed:
        return mesh
    # np.take along axis 0 is several times faster than fancy indexing for (V, 3) rows
    return SimpleMeshData(*(np.take(getattr(mesh, name), idx, axis=0) for name in _ATTRIBUTES))


def save_comp3811bin(path, mesh: SimpleMeshData, overwrite: bool = True) -> None:
    """Write ``mesh`` as ``.comp3811bin``, atomically (temporary file, then one rename).

    An indexed mesh is written as it is; a soup of ``N`` vertices is written with the
    indices ``0 .. N-1``, so :func:`load_comp3811bin` gives it back unchanged.

    Raises
    ------
    MeshFormatError
        A count does not fit in ``uint32`` or an attribute is non-finite (the loader would
        reject the file); nothing is written.
    FileExistsError
        ``path`` exists and ``overwrite`` is false.
    """
    path = Path(path)
    n = mesh.vertex_count
    idx = mesh.indices if mesh.is_indexed else np.arange(n, dtype=np.uint32)
    if n > _U32_MAX or idx.size > _U32_MAX:
        raise MeshFormatError(f"{path}: counts: V = {n}, I = {idx.size} do not fit in uint32")
    for name in _ATTRIBUTES:
        _check_finite(path, name, getattr(mesh, name))
    with atomic_output(path, overwrite) as tmp, open(tmp, "wb") as f:
        f.write(MAGIC + struct.pack("<II", n, idx.size))
        f.write(np.ascontiguousarray(idx, dtype="<u4").data)
        for name in _ATTRIBUTES:
            f.write(np.ascontiguousarray(getattr(mesh, name), dtype="<f4").data)


def size_of(v: int, i: int) -> int:
    """Byte size of a file with ``v`` vertices and ``i`` indices (without trailing bytes)."""
    return HEADER_SIZE + 4 * i + 36 * v


def _check_size(path: Path, size: int, v: int, i: int) -> None:
    """Raise naming the first section the file's ``size`` cannot hold."""
    end = HEADER_SIZE
    for name, nbytes in _section_sizes(v, i):
        if size < end + nbytes:
            raise MeshFormatError(
                f"{path}: {name}: truncated: the counts (V = {v}, I = {i}) need {nbytes} bytes at "
                f"offset {end}, the file has {size - end} (file size {size}, expected {size_of(v, i)})"
            )
        end += nbytes


def _check_finite(path: Path, name: str, a: np.ndarray) -> None:
    finite = np.isfinite(a)
    if not finite.all():  # the per-row reduction is slow; only pay for it to name the vertex
        bad = int(np.argmax(~finite.all(axis=1)))
        raise MeshFormatError(f"{path}: {name}: vertex {bad} is not finite: {a[bad].tolist()}")
