"""All of softraster's Numba code: compiled twins of the reference pipeline's inner loops.

Every kernel here is the twin of one or more NumPy functions in :mod:`softraster.pipeline`
(named in its docstring) and computes the same bits:

* float32 wherever the reference computes float32, with explicit ``np.float32`` constants
  (a bare Python float literal is float64 in Numba and would promote the arithmetic);
* the reference's operation order, e.g. ``((m0 x + m1 y) + m2 z) + m3``; no ``fastmath``
  (so no reassociation and no fused multiply-add);
* ``error_model="numpy"``: a float division by zero gives inf/NaN as in NumPy, never an
  exception;
* NumPy's ``np.maximum`` / ``np.clip`` semantics for NaN and signed zeros (:func:`np_maximum`,
  :func:`np_clip`), ``np.rint`` (round half to even), and arithmetic shifts for the
  reference's floor divisions by ``ONE`` (floor also for negative integers);
* integer arithmetic in int64 (edge functions, areas) and uint64 (depth keys).

Data layout. The vertex stage writes two words per vertex, each array of one word (structure
of arrays, so that its loop vectorises):

* ``xy``, ``int64``: the snapped window position ``x_fix | y_fix << 32`` (image orientation), or
  :data:`NOT_OK` when the vertex is outside a clip plane, not finite or not valid in window
  space (such triangles take the slow path, which recomputes the vertex's exact flags);
* ``key``: a ``uint32`` of two 16-bit fields, ``kx | ky << 16``, that say where the vertex
  lies among the pixel-centre lines: ``kx = first + last + 1`` where ``first`` / ``last`` are
  the first and last pixel-centre column at or right / at or left of the vertex, clamped to
  the viewport (``setup.centre_range`` of the vertex alone, ``first <= width``,
  ``last >= -1``): ``kx = 2 first`` between two centre lines (``last = first - 1``),
  ``2 first + 1`` on one (``last = first``). A triangle's pixel-centre box
  (``setup.pixel_bbox``) is empty in x exactly when its three ``kx`` are equal and even (all
  three corners between the same two centre lines, or beyond the same viewport edge): two
  XORs and an AND reject most triangles of the roll after three 4-byte loads. A vertex that
  is not ok gets :data:`KEY_ALWAYS` (odd in both fields: its triangles are never rejected
  here, and reach the exact classification).

Window depth and ``1/w`` are needed only at the corners of triangles that reach the
rasterizer, so they are computed there (:func:`window_depth`, the same bits as
``setup.to_window``), and so are the normals (:func:`_varyings`), for the corners of
fragments that win a pixel.

Kernels work on a *batch*: ``B`` consecutive draws of one mesh (``mats`` holds their
matrices; draw ``b``'s vertex ``v`` is entry ``b V + v`` of ``xy`` and ``key``). Each kernel
does one range of its work items (its first two arguments) and releases the GIL
(``nogil``): :mod:`~softraster.backends.numba_backend` calls it from several threads at once
on disjoint ranges. (Numba's ``parallel=True`` would do the same with twice the compile
time, and its threads spin while they wait, which costs a loaded machine dearly.) The small
helpers are inlined by Numba (``inline="always"``): left to LLVM, the raster and shade loops
run 3-5 times slower. The kernels that inline helpers taking arrays are compiled by
:class:`~softraster.backends.numba_passes.NoArrayCopies`, which keeps the inlined copies of
array arguments from being reference-counted (twice as fast a shade loop). The
results are deterministic: vertices and triangles are split into fixed ranges that write
disjoint outputs, and pixels into interleaved horizontal bands, each band visiting the
draws in order and each draw's triangles in submission order. The depth
resolve is the reference's per-pixel lexicographic minimum of ``(depth24, seq)``
(:mod:`softraster.pipeline.depth`), so the partition cannot change a result.

This module is imported only by :mod:`softraster.backends.numba_backend`, which is imported
only on first use: ``import softraster`` never loads Numba. Kernels compile on first call and
are cached on disk (``cache=True``); every array argument has one dtype and layout, so each
kernel has one signature.
"""

from __future__ import annotations

import sys

import numpy as np
from numba import njit, types
from llvmlite import ir
from numba.extending import intrinsic

from ..pipeline.depth import SEQ_BITS, SEQ_LIMIT
from ..pipeline.raster import DEPTH_MAX
from ..pipeline import output
from ..pipeline.setup import HALF, ONE, SUBPIXEL_BITS
from .numba_cache import key_on_dependencies
from .numba_passes import NoArrayCopies, inline_into_callers, prefer_512_bit_vectors

#: Flags of one vertex (:func:`vertex_flags`): bits 0-5 outside clip plane ``p``
#: (``clip.clip_planes`` order: near, far, left, right, bottom, top), as ``clip.outcodes``.
OUTSIDE_MASK = 0x3F
NONFINITE = 0x40  # a clip coordinate is NaN or infinite: ``clip.classify`` drops the triangle
WINDOW_INVALID = 0x80  # ``setup.to_window``'s ``valid`` is false: ``setup_triangles`` drops it

#: ``xy`` of a vertex that is not ok (see the module docstring): x = 0, y = -2**31.
NOT_OK = np.int64(-(1 << 63))
#: ``key`` of a vertex that is not ok: odd in x and in y (see the module docstring).
KEY_ALWAYS = np.uint32(0x00010001)
_KEY_ODD = np.uint32(0x00010001)
_KEY_LOW = np.uint32(0xFFFF)
_KEY_SHIFT = np.uint32(16)
_KEY_SHIFT_I32 = np.int32(16)
_I32 = np.int32
#: The vertex stage's int32 arithmetic holds for snapped positions up to this magnitude (the
#: backend checks ``(side + guard band + 2) * ONE`` against it), and a key's 16-bit fields
#: for sides up to ``MAX_KEY_SIDE`` pixels (``kx <= 2 * width``).
MAX_FIXED = (1 << 31) - 1
MAX_KEY_SIDE = (1 << 15) - 1
#: :data:`NOT_OK` as the two int32 halves the vertex stage stores (x, the low half, first).
_NOT_OK_X, _NOT_OK_Y = np.int32(0), np.int32(-(1 << 31))
if sys.byteorder != "little":  # (the vertex stage stores each xy word as two int32 halves)
    raise ImportError("softraster's Numba kernels assume a little-endian machine")

#: Columns of a set-up piece of a clipped triangle (``int32``): corners (swapped so that the
#: doubled area is positive), triangle index within its draw (submission index minus the
#: draw's first), the draw's place in its batch.
REC_V0, REC_V1, REC_V2, REC_TRI, REC_DRAW = range(5)
REC_COLUMNS = 5

#: Indices into the ``view`` argument, ``(6,) float32``: the guard band's ``w`` factors
#: (``clip.clip_planes(...)[2, 3]`` and ``[4, 3]``), ``F32(width / 2)``, ``F32(height / 2)``,
#: and ``to_window``'s validity limits ``width / 2 + guard_px + 1`` (exact in float32).
VIEW_GX, VIEW_GY, VIEW_HALF_W, VIEW_HALF_H, VIEW_LIM_X, VIEW_LIM_Y = range(6)

_SEQ_SHIFT = np.uint64(SEQ_BITS)
_SEQ_TOP = np.uint64(SEQ_LIMIT - 1)
_DEPTH_MAX_F = float(DEPTH_MAX)


# ---- scalar helpers with NumPy's exact semantics ------------------------------------------


@njit(cache=True, inline="always")
def np_maximum(a, b):
    """``np.maximum(a, b)`` for scalars: NaN propagates, ``maximum(0, -0.0)`` is ``-0.0``."""
    if a > b or a != a:
        return a
    return b


@njit(cache=True, inline="always")
def np_clip(x, lo, hi):
    """``np.clip(x, lo, hi)`` for scalars: NaN passes through, ``clip(-0.0, 0, 1)`` is ``-0.0``."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit(cache=True, inline="always")
def clamp01(c):
    """Twin of ``output.clamp01`` for one float32: NaN becomes +0, then clip to [0, 1]."""
    if c != c:
        return np.float32(0.0)
    return np_clip(c, np.float32(0.0), np.float32(1.0))


@njit(cache=True, inline="always")
def _chunk(i, n_items, n_chunks):
    """``[lo, hi)`` of chunk ``i`` when ``n_items`` are cut into ``n_chunks`` even ranges."""
    return (i * n_items) // n_chunks, ((i + 1) * n_items) // n_chunks


# ---- stage 1-3, per vertex -----------------------------------------------------------------


@intrinsic
def _prefetch_for_writing(typingctx, ary, index):
    """Asks the CPU to fetch the cache line of ``ary[index]`` (a C-contiguous array, an int64
    index inside it) for writing (LLVM's ``llvm.prefetch``): a hint, which changes no value
    and cannot fault."""

    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        ptr = builder.bitcast(builder.gep(data, [args[1]]), ir.IntType(8).as_pointer())
        i32 = ir.IntType(32)
        fn = builder.module.declare_intrinsic("llvm.prefetch", [ptr.type],
                                              ir.FunctionType(ir.VoidType(), [ptr.type, i32, i32, i32]))
        builder.call(fn, [ptr, i32(1), i32(3), i32(1)])  # (for writing, kept in every cache level, data)
        return context.get_dummy_value()

    return types.none(ary, index), codegen


@njit(cache=True, inline="always")
def _clip_position(x, y, z, m, r):
    """Row ``r`` of ``vertex.transform_positions``: ``((m0 x + m1 y) + m2 z) + m3``, float32."""
    return ((m[r, 0] * x + m[r, 1] * y) + m[r, 2] * z) + m[r, 3]


@njit(cache=True, error_model="numpy")
def _vertex_range(px, py, pz, m, view, width, height, xy, key):
    """:func:`vertex_stage` on one range (views starting at 0, so that the loop vectorises).

    The snapped positions and the keys are computed in int32 (the guard band bounds them:
    :data:`MAX_FIXED`; every intermediate is cast back to int32, as Numba widens integer
    arithmetic to int64): 8 lanes per 256-bit register where int64 gives 4, about 1.5 times faster. The
    ``xy`` word is stored as its two int32 halves (little-endian: ``x_fix`` is the low one), as
    LLVM vectorises an interleaving store but not a widening, shift and or."""
    m00, m01, m02, m03 = m[0, 0], m[0, 1], m[0, 2], m[0, 3]
    m10, m11, m12, m13 = m[1, 0], m[1, 1], m[1, 2], m[1, 3]
    m20, m21, m22, m23 = m[2, 0], m[2, 1], m[2, 2], m[2, 3]
    m30, m31, m32, m33 = m[3, 0], m[3, 1], m[3, 2], m[3, 3]
    gx, gy = view[VIEW_GX], view[VIEW_GY]
    half_w, half_h = view[VIEW_HALF_W], view[VIEW_HALF_H]
    lim_x, lim_y = view[VIEW_LIM_X], view[VIEW_LIM_Y]
    one = np.float32(ONE)
    zero = np.float32(0.0)
    y_flip, w32, h32 = _I32(height * ONE), _I32(width), _I32(height)
    half, bits, i0, i1 = _I32(HALF), _I32(SUBPIXEL_BITS), _I32(0), _I32(1)
    xy_halves = xy.view(np.int32)  # (x_fix, y_fix) of vertex v at 2 v, 2 v + 1
    prefer_512_bit_vectors()
    for v in range(px.shape[0]):
        x, y, z = px[v], py[v], pz[v]
        # vertex.transform_positions (w = 1: the last column is added as is)
        cx = ((m00 * x + m01 * y) + m02 * z) + m03
        cy = ((m10 * x + m11 * y) + m12 * z) + m13
        cz = ((m20 * x + m21 * y) + m22 * z) + m23
        cw = ((m30 * x + m31 * y) + m32 * z) + m33
        # clip.outcodes: inside every plane, and finite (x - x == 0 is false for NaN and inf).
        # Only w is tested: inside the planes and with w finite, z is finite, and an infinite x
        # or y (where g w overflows) makes x_win or y_win infinite, which is not valid below.
        gx_w, gy_w = gx * cw, gy * cw
        inside = (cz >= -cw) & (cz <= cw) & (cx >= -gx_w) & (cx <= gx_w) & (cy >= -gy_w) & (cy <= gy_w)
        finite = cw - cw == zero
        # setup.to_window (its isfinite(z_win) holds here: |z| <= w and w > 0)
        x_win = (cx / cw + np.float32(1.0)) * half_w
        y_win = (cy / cw + np.float32(1.0)) * half_h
        dx, dy = x_win - half_w, y_win - half_h
        valid = (cw > zero) & (dx <= lim_x) & (dx >= -lim_x) & (dy <= lim_y) & (dy >= -lim_y)
        ok = inside & finite & valid
        x_fix = _I32(np.rint(x_win * one)) if ok else i0
        y_fix = _I32(y_flip - _I32(np.rint(y_win * one))) if ok else i0
        # setup.centre_range of the vertex alone: first centre at or right of it, last at or left
        first_x = min(max(_I32(-_I32(_I32(half - x_fix) >> bits)), i0), w32)
        last_x = min(max(_I32(_I32(x_fix - half) >> bits), -i1), _I32(w32 - i1))
        first_y = min(max(_I32(-_I32(_I32(half - y_fix) >> bits)), i0), h32)
        last_y = min(max(_I32(_I32(y_fix - half) >> bits), -i1), _I32(h32 - i1))
        xy_halves[2 * v] = x_fix if ok else _NOT_OK_X
        xy_halves[2 * v + 1] = y_fix if ok else _NOT_OK_Y
        kx, ky = _I32(_I32(first_x + last_x) + i1), _I32(_I32(first_y + last_y) + i1)
        key[v] = np.uint32(_I32(kx | _I32(ky << _KEY_SHIFT_I32))) if ok else KEY_ALWAYS


@njit(cache=True, nogil=True, error_model="numpy")
def vertex_stage(lo_item, hi_item, px, py, pz, mats, view, width, height, n_chunks, xy, key):
    """Per-vertex work of a batch of draws of one mesh, once per stored vertex and draw (a
    soup: once per corner).

    Twin of ``vertex.transform_positions`` (gl_Position), ``clip.outcodes`` and
    ``setup.to_window`` (divide, viewport, snap, ``valid``), followed by the per-corner part
    of ``setup.pixel_bbox``. Output layout: see the module docstring; draw ``b``'s vertex
    ``v`` is entry ``b * V + v``.

    Parameters
    ----------
    px, py, pz : (V,) float32 -- object positions, one array per coordinate
    mats : (B, 4, 4) float32 -- uProjCameraWorld of each draw
    view : (6,) float32 -- see ``VIEW_*``
    width, height, n_chunks : int -- ``n_chunks`` vertex ranges per draw, work items
        ``b * n_chunks + c``: this call does items ``lo_item .. hi_item - 1``
    xy : (>= B V,) int64, out; key : (>= B V,) uint32, out
    """
    n = px.shape[0]
    for item in range(lo_item, hi_item):
        b, c = item // n_chunks, item % n_chunks
        lo, hi = _chunk(c, n, n_chunks)
        base = b * n
        _vertex_range(px[lo:hi], py[lo:hi], pz[lo:hi], mats[b], view, width, height, xy[base + lo:base + hi],
                      key[base + lo:base + hi])


@njit(cache=True, nogil=True)
def position_columns(positions, columns, lo, hi):
    """``columns[:] = positions.T`` (twin of ``vertex.position_columns``: ``(V, 3)`` float32
    -> ``(3, V)``) and, in the same pass, ``lo`` / ``hi`` ``(3,) float32`` the columns'
    ``min`` / ``max`` (``render.mesh_bounds``; NaN where a column holds one, as there).
    ``V >= 1``. (NumPy's transposing copy and its two reductions read the positions three
    times: a figure-3 soup's 6 MB cost a frame 1.3 ms.) A zero's sign in ``lo`` / ``hi`` may
    differ from NumPy's (which of 0 and -0 a reduction keeps is its own): the box only
    decides which draws are skipped, and either sign gives the same test."""
    x_lo = x_hi = positions[0, 0]
    y_lo = y_hi = positions[0, 1]
    z_lo = z_hi = positions[0, 2]
    nan_x = nan_y = nan_z = False
    for v in range(positions.shape[0]):
        x, y, z = positions[v, 0], positions[v, 1], positions[v, 2]
        columns[0, v], columns[1, v], columns[2, v] = x, y, z
        x_lo, x_hi, nan_x = min(x_lo, x), max(x_hi, x), nan_x | (x != x)
        y_lo, y_hi, nan_y = min(y_lo, y), max(y_hi, y), nan_y | (y != y)
        z_lo, z_hi, nan_z = min(z_lo, z), max(z_hi, z), nan_z | (z != z)
    nan = np.float32(np.nan)
    lo[0], hi[0] = (nan, nan) if nan_x else (x_lo, x_hi)
    lo[1], hi[1] = (nan, nan) if nan_y else (y_lo, y_hi)
    lo[2], hi[2] = (nan, nan) if nan_z else (z_lo, z_hi)


@njit(cache=True, error_model="numpy")
def vertex_flags(v, px, py, pz, m, view):
    """Exact flags of mesh vertex ``v`` under ``m`` (bits ``OUTSIDE_MASK``, ``NONFINITE``,
    ``WINDOW_INVALID``): twin of ``clip.outcodes`` and of ``setup.to_window``'s ``valid``."""
    x, y, z = px[v], py[v], pz[v]
    cx, cy = _clip_position(x, y, z, m, 0), _clip_position(x, y, z, m, 1)
    cz, cw = _clip_position(x, y, z, m, 2), _clip_position(x, y, z, m, 3)
    gx_w, gy_w = view[VIEW_GX] * cw, view[VIEW_GY] * cw
    flags = 0
    if cz < -cw:
        flags |= 1
    if cz > cw:
        flags |= 2
    if cx < -gx_w:
        flags |= 4
    if cx > gx_w:
        flags |= 8
    if cy < -gy_w:
        flags |= 16
    if cy > gy_w:
        flags |= 32
    if not (np.isfinite(cx) and np.isfinite(cy) and np.isfinite(cz) and np.isfinite(cw)):
        flags |= NONFINITE
    half_w, half_h = view[VIEW_HALF_W], view[VIEW_HALF_H]
    x_win = (cx / cw + np.float32(1.0)) * half_w
    y_win = (cy / cw + np.float32(1.0)) * half_h
    z_win = np.float32(0.5) * (cz / cw) + np.float32(0.5)
    valid = (cw > np.float32(0.0)) and abs(x_win - half_w) <= view[VIEW_LIM_X] \
        and abs(y_win - half_h) <= view[VIEW_LIM_Y] and np.isfinite(z_win)
    if not valid:
        flags |= WINDOW_INVALID
    return flags


@njit(cache=True, error_model="numpy", inline="always")
def window_depth(v, b, n_vert, px, py, pz, mats, extra_depth):
    """``(z_win, inv_w)`` float32 of batch vertex ``v`` of draw ``b`` (its vertex ``v - b V``):
    twin of ``setup.to_window``'s ``np.clip(z_win, 0, 1)`` and ``1 / w``. Vertices that
    clipping made (``v >= B V``) have theirs in ``extra_depth``. (The caller knows the draw:
    an integer division per corner costs the raster and shade loops dearly.)"""
    n_batch = mats.shape[0] * n_vert
    if v >= n_batch:
        return extra_depth[v - n_batch, 0], extra_depth[v - n_batch, 1]
    u = v - b * n_vert
    x, y, z = px[u], py[u], pz[u]
    cz, cw = _clip_position(x, y, z, mats[b], 2), _clip_position(x, y, z, mats[b], 3)
    z_win = np.float32(0.5) * (cz / cw) + np.float32(0.5)
    return np_clip(z_win, np.float32(0.0), np.float32(1.0)), np.float32(1.0) / cw


# ---- stage 2-3, per triangle ---------------------------------------------------------------


@njit(cache=True, inline="always")
def _corners(indices, t, base):
    """Primitive assembly (``vertex.assemble_triangles``): batch vertices of triangle ``t``."""
    return base + np.int64(indices[3 * t]), base + np.int64(indices[3 * t + 1]), base + np.int64(indices[3 * t + 2])


@njit(cache=True, inline="always")
def _box(p0, p1, p2, width, height):
    """Twin of ``setup.pixel_bbox`` (``centre_range`` of the corners' min and max) from the
    corners' ``xy`` words: ``(x0, x1, y0, y1)``, inclusive, empty where ``x0 > x1``."""
    xa, xb, xc = (p0 << 32) >> 32, (p1 << 32) >> 32, (p2 << 32) >> 32
    ya, yb, yc = p0 >> 32, p1 >> 32, p2 >> 32
    x0 = max(-((HALF - min(min(xa, xb), xc)) >> SUBPIXEL_BITS), 0)
    x1 = min((max(max(xa, xb), xc) - HALF) >> SUBPIXEL_BITS, width - 1)
    y0 = max(-((HALF - min(min(ya, yb), yc)) >> SUBPIXEL_BITS), 0)
    y1 = min((max(max(ya, yb), yc) - HALF) >> SUBPIXEL_BITS, height - 1)
    return x0, x1, y0, y1


_REJECT, _KEEP, _KEEP_SWAPPED, _CROSSING = 0, 1, 2, 3


@njit(cache=True, error_model="numpy")
def _classify_slow(i0, i1, i2, v_first, px, py, pz, m, view):
    """The exact classification of a triangle with a corner that is not ok (``clip.classify``,
    then ``setup.setup_triangles``'s validity test): crossing, or dropped."""
    f0 = vertex_flags(v_first + np.int64(i0), px, py, pz, m, view)
    f1 = vertex_flags(v_first + np.int64(i1), px, py, pz, m, view)
    f2 = vertex_flags(v_first + np.int64(i2), px, py, pz, m, view)
    f_any = f0 | f1 | f2
    if f_any & NONFINITE:  # a non-finite corner drops the triangle
        return _REJECT
    if f0 & f1 & f2 & OUTSIDE_MASK:  # all corners outside one plane: dropped
        return _REJECT
    if f_any & OUTSIDE_MASK:  # crossing: to be clipped
        return _CROSSING
    return _REJECT  # inside, but a corner is invalid in window space: setup drops it


@njit(cache=True, inline="always")
def _box_empty(k0, k1, k2):
    """Whether ``setup.pixel_bbox`` of a triangle is empty, from its corners' keys: it is empty
    in x (or y) iff their kx (ky) are equal and even (see the module docstring)."""
    d = (k0 ^ k1) | (k0 ^ k2) | (k0 & _KEY_ODD)
    return (d & _KEY_LOW) == 0 or (d >> _KEY_SHIFT) == 0


#: Boxes of at most this many pixel centres are tested centre by centre in setup (:func:`_kept`).
TESTED_CENTRES = 4


@njit(cache=True)
def _kept(t, p0, p1, p2, cull_back_faces, width, height):
    """``setup.setup_triangles``' facing and culling of triangle ``t`` (its corners' ``xy``
    words, all ok): ``(kept, record)``, the record ``~t`` for a front face (y points down: a
    negative area; corners 1 and 2 to be swapped), ``t`` for a back face that is kept.

    Also not kept: a triangle whose pixel-centre box holds at most :data:`TESTED_CENTRES`
    centres and that covers none of them (the rasterizer's test of each, :func:`_covers`): it
    makes no fragment. Most triangles of a dense mesh that pass the box test are such (the
    roll's, one centre each: 70 %; figure 3's: a fifth more), and here the test costs a few
    operations where the rasterizer would gather the corners again. (A call, not inlined:
    it runs for the few triangles the box test keeps, and compiles once, not three times.)"""
    area2 = _doubled_area((p0 << 32) >> 32, p0 >> 32, (p1 << 32) >> 32, p1 >> 32, (p2 << 32) >> 32, p2 >> 32)
    if area2 < 0:
        kept, record, q1, q2 = True, ~t, p2, p1  # (the corners in the rasterizer's order)
    else:
        kept, record, q1, q2 = not cull_back_faces and area2 != 0, t, p1, p2
    if kept:
        x0, x1, y0, y1 = _box(p0, p1, p2, width, height)
        if (x1 - x0 + 1) * (y1 - y0 + 1) <= TESTED_CENTRES:
            kept = False
            for row in range(y0, y1 + 1):
                for col in range(x0, x1 + 1):
                    kept = kept or _covers(p0, q1, q2, col * ONE + HALF, row * ONE + HALF)
    return kept, record


@njit(cache=True, inline="always")
def _covers(p0, p1, p2, cx, cy):
    """Whether the triangle of corners ``p0, p1, p2`` (``xy`` words, in the rasterizer's order)
    covers the point ``(cx, cy)`` (fixed point): :func:`rasterize`'s test, ``E + bias >= 0``
    on its three edges (``raster.rasterize`` with the tie rule of :func:`_edge`)."""
    (a0, b0, c0, t0, a1, b1, c1, t1, a2, b2, c2, t2), _ = _edges_and_area(p0, p1, p2)
    return a0 * cx + b0 * cy + c0 + t0 >= 0 and a1 * cx + b1 * cy + c1 + t1 >= 0 and a2 * cx + b2 * cy + c2 + t2 >= 0


@njit(cache=True, error_model="numpy", inline="always")
def _set_up_one(t, i0, i1, i2, xy, key, px, py, pz, m, view, cull_back_faces, width, height, out, n_out, crossing,
                n_cross):
    """The setup of triangle ``t`` (corners ``i0, i1, i2``) of one draw: dropped if its box
    holds no pixel centre; listed in ``crossing`` if it crosses a plane (:func:`_classify_slow`);
    else written to ``out[n_out]`` (as ``t``, or ``~t`` when it is a front face) and counted if
    :func:`_kept` keeps it (the next kept one overwrites a record that is not kept). Returns
    the new ``n_out, n_cross``. (Inlined into loops compiled by ``NoArrayCopies``: its array
    arguments cost no reference counting per triangle.)"""
    if _box_empty(key[i0], key[i1], key[i2]):
        return n_out, n_cross
    p0, p1, p2 = xy[i0], xy[i1], xy[i2]
    if p0 == NOT_OK or p1 == NOT_OK or p2 == NOT_OK:
        if _classify_slow(i0, i1, i2, 0, px, py, pz, m, view) == _CROSSING:
            crossing[n_cross] = t
            n_cross += 1
        return n_out, n_cross
    kept, out[n_out] = _kept(t, p0, p1, p2, cull_back_faces, width, height)
    return n_out + kept, n_cross


@njit(cache=True, error_model="numpy", pipeline_class=NoArrayCopies)
def _setup_range(idx, n, t_first, xy, key, px, py, pz, m, view, cull_back_faces, width, height, out, crossing):
    """:func:`setup_triangles` on ``n`` triangles of one draw, ``t_first ..``
    (:func:`_set_up_one` each).

    ``idx`` is the index buffer from triangle ``t_first`` on; ``xy`` and ``key`` start at the
    draw's first vertex (mesh vertex 0), so every index is non-negative from 0 (no
    wrap-around tests in the loop). Returns the numbers of kept and crossing triangles.
    """
    n_out = n_cross = 0
    for k in range(n):
        n_out, n_cross = _set_up_one(t_first + k, idx[3 * k], idx[3 * k + 1], idx[3 * k + 2], xy, key, px, py, pz, m,
                                     view, cull_back_faces, width, height, out, n_out, crossing, n_cross)
    return n_out, n_cross


@njit(cache=True, error_model="numpy", pipeline_class=NoArrayCopies)
def _setup_pair(idx, n, xy_a, key_a, m_a, out_a, crossing_a, xy_b, key_b, m_b, out_b, crossing_b, px, py, pz, view,
                cull_back_faces, width, height):
    """:func:`_setup_range` of all the triangles of two draws ``a`` and ``b`` of one mesh, in
    one pass over the index buffer (which the draws share: it is read from memory once for
    both, 7-20 % faster). Returns the numbers of kept and crossing triangles of ``a``, then of
    ``b``."""
    n_out_a = n_cross_a = n_out_b = n_cross_b = 0
    for k in range(n):
        i0, i1, i2 = idx[3 * k], idx[3 * k + 1], idx[3 * k + 2]  # primitive assembly
        n_out_a, n_cross_a = _set_up_one(k, i0, i1, i2, xy_a, key_a, px, py, pz, m_a, view, cull_back_faces, width,
                                         height, out_a, n_out_a, crossing_a, n_cross_a)
        n_out_b, n_cross_b = _set_up_one(k, i0, i1, i2, xy_b, key_b, px, py, pz, m_b, view, cull_back_faces, width,
                                         height, out_b, n_out_b, crossing_b, n_cross_b)
    return n_out_a, n_cross_a, n_out_b, n_cross_b


@njit(cache=True, nogil=True, error_model="numpy")
def setup_triangles(lo_item, hi_item, indices, n_tri, xy, key, px, py, pz, mats, view, cull_back_faces, width, height,
                    n_chunks, rec, rec_count, crossing, crossing_count):
    """Classify and set up the triangles of a batch of draws; keep those that can cover a
    pixel centre.

    Twin of ``vertex.assemble_triangles``, the per-triangle part of ``clip.classify`` and
    ``setup.setup_triangles`` (with ``setup.doubled_area`` and ``setup.pixel_bbox``). The
    tests are the reference's, in a cheaper order (the kept set is their intersection, so
    the order cannot matter): the pixel-centre box first, because most triangles of a dense
    mesh far away (the roll: about 0.02 px each) hold no pixel centre. One test of the
    rasterizer's is made here too (:func:`_kept`): a triangle whose box is one centre it
    does not cover is dropped (``raster.rasterize`` makes no fragment of it).

    Parameters
    ----------
    indices : (3 T,) uint32 -- index buffer (a soup's is ``0, 1, 2, ..., 3 T - 1``)
    n_tri : int, T
    xy, key : (>= B V,) -- :func:`vertex_stage` output
    px, py, pz, mats, view, width, height -- as for :func:`vertex_stage`
    n_chunks : int -- triangle ranges per draw, work items as for :func:`vertex_stage`
    rec : (>= B T,) int32, out -- kept triangle ``t`` of draw ``b``, chunk ``c``: from entry
        ``b T + lo_c`` (``lo_c`` the chunk's first triangle), ``rec_count[b, c]`` of them;
        ``~t`` when it is a front face (``setup_triangles`` swaps two corners)
    crossing : (>= B T,) int32, out -- triangles that cross a clip plane and must be
        clipped, laid out as ``rec``, ``crossing_count[b, c]`` of them
    """
    n_vert = px.shape[0]
    for item in range(lo_item, hi_item):
        b, c = item // n_chunks, item % n_chunks
        lo, hi = _chunk(c, n_tri, n_chunks)
        r = b * n_tri
        base = b * n_vert
        n_out, n_cross = _setup_range(indices[3 * lo:3 * hi], hi - lo, lo, xy[base:], key[base:], px, py, pz,
                                      mats[b], view, cull_back_faces, width, height, rec[r + lo:r + hi],
                                      crossing[r + lo:r + hi])
        rec_count[b, c] = n_out
        crossing_count[b, c] = n_cross


@njit(cache=True, nogil=True, error_model="numpy")
def draw_stages(lo_item, hi_item, indices, n_tri, px, py, pz, mats, view, width, height, cull_back_faces, xy, key, rec,
                rec_count, crossing, crossing_count):
    """:func:`vertex_stage`, then :func:`setup_triangles`, of whole draws of a batch: work item
    ``i`` is draws ``2 i`` and ``2 i + 1`` (the last one alone if ``B`` is odd), their
    triangles set up in one pass (:func:`_setup_pair`). The same outputs as the two kernels
    (``rec_count`` and ``crossing_count`` are ``(B, 1)``); the setup reads the draws' keys
    while they are still in this core's cache, and no thread waits for the others between
    the stages."""
    n_vert, n_draws = px.shape[0], mats.shape[0]
    for item in range(lo_item, hi_item):
        a, b = 2 * item, min(2 * item + 1, n_draws - 1)
        for d in range(a, b + 1):
            _vertex_range(px, py, pz, mats[d], view, width, height, xy[d * n_vert:(d + 1) * n_vert],
                          key[d * n_vert:(d + 1) * n_vert])
        va, vb, ta, tb = a * n_vert, b * n_vert, a * n_tri, b * n_tri
        if b > a:
            rec_count[a, 0], crossing_count[a, 0], rec_count[b, 0], crossing_count[b, 0] = _setup_pair(
                indices, n_tri, xy[va:], key[va:], mats[a], rec[ta:ta + n_tri], crossing[ta:ta + n_tri], xy[vb:],
                key[vb:], mats[b], rec[tb:tb + n_tri], crossing[tb:tb + n_tri], px, py, pz, view, cull_back_faces,
                width, height)
        else:  # (t_first an int64 as setup_triangles passes it, not a literal 0: one compile of _setup_range)
            rec_count[a, 0], crossing_count[a, 0] = _setup_range(indices, n_tri, np.int64(0), xy[va:], key[va:], px,
                                                                 py, pz, mats[a], view, cull_back_faces, width, height,
                                                                 rec[ta:ta + n_tri], crossing[ta:ta + n_tri])


@njit(cache=True)
def setup_pieces(corners, xy, width, height, cull_back_faces, pieces):
    """Twin of ``setup.setup_triangles`` for the pieces that clipping made (explicit corners,
    the new vertices valid or not in window space: ``xy`` is :data:`NOT_OK` where not).

    ``corners`` (P, 3) int64 batch vertices; ``pieces`` (P, 8) int32 in/out: columns
    ``REC_TRI`` (submission index minus the draw's first) and ``REC_DRAW`` (draw in the batch)
    are given; the corners (swapped for front faces) are written. Returns how many pieces are
    kept; they are moved to the front, in order.
    """
    n = 0
    for j in range(corners.shape[0]):
        i0, i1, i2 = corners[j, 0], corners[j, 1], corners[j, 2]
        p0, p1, p2 = xy[i0], xy[i1], xy[i2]
        if p0 == NOT_OK or p1 == NOT_OK or p2 == NOT_OK:
            continue
        x0, x1, y0, y1 = _box(p0, p1, p2, width, height)
        if x0 > x1 or y0 > y1:
            continue
        area2 = _doubled_area((p0 << 32) >> 32, p0 >> 32, (p1 << 32) >> 32, p1 >> 32, (p2 << 32) >> 32, p2 >> 32)
        if cull_back_faces:
            if area2 >= 0:
                continue
        elif area2 == 0:
            continue
        if area2 < 0:
            i1, i2 = i2, i1
        tri, draw = pieces[j, REC_TRI], pieces[j, REC_DRAW]
        pieces[n, REC_V0], pieces[n, REC_V1], pieces[n, REC_V2] = i0, i1, i2
        pieces[n, REC_TRI], pieces[n, REC_DRAW] = tri, draw
        n += 1
    return n


# ---- stage 4-5: coverage, depth, depth test ------------------------------------------------


@njit(cache=True, inline="always")
def _edge(xs, ys, xe, ye):
    """The edge from corner ``(xs, ys)`` to ``(xe, ye)`` as ``(a, b, c, bias)``, int64: twin of
    ``setup.edge_coefficients`` (``E = a Px + b Py + c``; llvmpipe's tie rule: an edge that runs
    up, or runs left horizontally, owns the centres on it) and ``raster.rasterize``'s ``bias``
    (0 on an edge that owns its centres, else -1: covered iff ``E + bias >= 0``)."""
    dx, dy = xe - xs, ye - ys
    bias = 0 if (dy < 0 or (dy == 0 and dx < 0)) else -1
    return -dy, dx, dy * xs - dx * ys, bias


#: Boxes at least this many pixels wide (less one) find each row's covered centres from the
#: edge functions (:func:`_span`) rather than test every centre of the box: three divisions
#: and roundings a row cost more than a few tests.
SPAN_MIN_WIDTH = 8


@njit(cache=True, inline="always")
def _span(e, step, x0, lo, hi):
    """``[lo, hi]`` narrowed to the columns ``x0 + k`` where ``e + k step >= 0`` (one edge's
    ``E + bias`` at column ``x0`` and its change per column, int64), exactly: the same
    centres as testing each. Empty where ``lo > hi``; ``lo`` only grows.

    By float64 division, cheaper than an integer one, and exact: ``|e| < 2**53`` (the guard
    band bounds the edge functions far below that), so ``e`` and ``step`` convert exactly,
    and the rounded quotient of two integers lies on the same side of every integer as the
    exact one (it moves by at most ``|e / step| 2**-53 < 1 / |step|``, the least distance
    from a quotient that is not an integer to one): its ``ceil`` and ``floor`` are exact."""
    if step > 0:  # k >= -e / step
        lo = max(lo, x0 + np.int64(np.ceil(np.float64(-e) / np.float64(step))))
    elif step < 0:  # k <= e / -step (none where e < 0)
        hi = min(hi, x0 + np.int64(np.floor(np.float64(e) / np.float64(-step))))
    elif e < 0:
        hi = lo - 1
    return lo, hi


@njit(cache=True, inline="always")
def _doubled_area(xa, ya, xb, yb, xc, yc):
    """Twin of ``setup.doubled_area`` for one triangle (int64)."""
    return (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa)


@njit(cache=True, inline="always")
def _edges_and_area(p0, p1, p2):
    """The three edges of the triangle of corners ``p0, p1, p2`` (``xy`` words, in the
    rasterizer's order) as one tuple of ``(a, b, c, bias)`` (:func:`_edge`; edge ``i`` runs
    from corner ``i + 1`` to ``i + 2``), and its doubled area (float64)."""
    xa, ya = (p0 << 32) >> 32, p0 >> 32
    xb, yb = (p1 << 32) >> 32, p1 >> 32
    xc, yc = (p2 << 32) >> 32, p2 >> 32
    edges = _edge(xb, yb, xc, yc) + _edge(xc, yc, xa, ya) + _edge(xa, ya, xb, yb)
    return edges, np.float64(_doubled_area(xa, ya, xb, yb, xc, yc))


@njit(cache=True, inline="always")
def _record(s, n_mesh_rec, n_tri, rec, indices, n_vert, pieces):
    """Corners (swapped as set up), draw in the batch and triangle index of record ``s``: a
    mesh triangle (``s < B T``, entry ``s`` of ``rec``) or a piece (``pieces[s - B T]``).
    (A batch of one draw, ``B = 1``, skips the integer division: on a dense mesh it costs
    the shading of a pixel as much as its divisions do.)"""
    b = s // n_tri if n_mesh_rec > n_tri else 0
    return _record_of_draw(s, b, n_mesh_rec, n_tri, rec, indices, n_vert, pieces)


@njit(cache=True, inline="always")
def _record_of_draw(s, b, n_mesh_rec, n_tri, rec, indices, n_vert, pieces):
    """:func:`_record` of a record of draw ``b`` (known to the caller: no division)."""
    if s < n_mesh_rec:
        r = np.int64(rec[s])
        t = r if r >= 0 else ~r
        i0, i1, i2 = _corners(indices, t, b * n_vert)
        if r < 0:
            i1, i2 = i2, i1
        return i0, i1, i2, b, t
    j = s - n_mesh_rec
    return (np.int64(pieces[j, REC_V0]), np.int64(pieces[j, REC_V1]), np.int64(pieces[j, REC_V2]),
            np.int64(pieces[j, REC_DRAW]), np.int64(pieces[j, REC_TRI]))


@njit(cache=True, inline="always", error_model="numpy")
def _corner_depths(i0, i1, i2, b, n_vert, px, py, pz, mats, extra_depth):
    """The window depths of a triangle's corners (batch vertices of draw ``b``), float64."""
    return (np.float64(window_depth(i0, b, n_vert, px, py, pz, mats, extra_depth)[0]),
            np.float64(window_depth(i1, b, n_vert, px, py, pz, mats, extra_depth)[0]),
            np.float64(window_depth(i2, b, n_vert, px, py, pz, mats, extra_depth)[0]))


@njit(cache=True, inline="always", error_model="numpy")
def _raster_rows(r0, r1, x0, x1, edges, area2, depths, s, seq, depth_test, width, batch_id, clear_key, key, winner,
                 stamp, won, won_at, touched, touched_at, cols, rows):
    """Rows ``r0 .. r1`` of a triangle (its box's columns ``x0 .. x1``, its edges' ``a, b, c,
    bias`` from :func:`_edge` as a 12-tuple, doubled area, corners' depths as a 3-tuple,
    record ``s``, sequence number): twin of ``raster.rasterize`` (pixel centres, exact int64
    edge functions, the tie rule of :func:`_edge`), ``raster.barycentrics`` and
    ``raster.depth24`` (float64: ``E / area2``, ``((b0 z0 + b1 z1) + b2 z2)``, clip,
    ``rint``), ``depth.fragment_keys`` and ``depth.depth_test``. The fragments are listed first (``cols``, ``rows``: each centre of
    the box, or of a wide box's row span (:func:`_span`), listed and kept if covered, without
    a branch: a small triangle's coverage moves from row to row too irregularly to predict),
    then keyed and tested in order. Pixels won are listed from ``won_at`` (this batch's first
    win) and ``touched_at`` (the frame's); returns where the lists end. (Unsigned indices
    into the fragment lists: no test for negative ones.)"""
    a0, b0, c0, t0, a1, b1, c1, t1, a2, b2, c2, t2 = edges
    za, zb, zc = depths
    cx0 = x0 * ONE + HALF
    n = 0
    for row in range(r0, r1 + 1):
        cy = row * ONE + HALF
        e0 = a0 * cx0 + b0 * cy + c0 + t0
        e1 = a1 * cx0 + b1 * cy + c1 + t1
        e2 = a2 * cx0 + b2 * cy + c2 + t2
        col_lo, col_hi = x0, x1
        if x1 - x0 >= SPAN_MIN_WIDTH:  # the row's covered centres, from the edge functions
            col_lo, col_hi = _span(e0, a0 * ONE, x0, col_lo, col_hi)
            col_lo, col_hi = _span(e1, a1 * ONE, x0, col_lo, col_hi)
            col_lo, col_hi = _span(e2, a2 * ONE, x0, col_lo, col_hi)
            skip = col_lo - x0
            e0 += a0 * ONE * skip
            e1 += a1 * ONE * skip
            e2 += a2 * ONE * skip
        pix0 = row * width + col_lo  # (the row's lines, fetched while the band's fragments are listed)
        _prefetch_for_writing(stamp, pix0)
        _prefetch_for_writing(key, pix0)
        _prefetch_for_writing(winner, pix0)
        for col in range(col_lo, col_hi + 1):
            cols[np.uint64(n)], rows[np.uint64(n)] = col, row
            n += (e0 >= 0) & (e1 >= 0) & (e2 >= 0)
            e0 += a0 * ONE
            e1 += a1 * ONE
            e2 += a2 * ONE
    for i in range(n):
        col, row = cols[np.uint64(i)], rows[np.uint64(i)]
        pix = row * width + col
        if depth_test:
            cx, cy = col * ONE + HALF, row * ONE + HALF
            q0 = np.float64(a0 * cx + b0 * cy + c0) / area2
            q1 = np.float64(a1 * cx + b1 * cy + c1) / area2
            q2 = np.float64(a2 * cx + b2 * cy + c2) / area2
            z = (q0 * za + q1 * zb) + q2 * zc
            k = (np.uint64(np.int64(np.rint(np_clip(z, 0.0, 1.0) * _DEPTH_MAX_F))) << _SEQ_SHIFT) | seq
        else:
            k = _SEQ_TOP - seq
        last = stamp[pix]
        held = key[pix] if last >= 0 else clear_key
        if k < held:  # depth.depth_test (equal keys: the first piece of a clipped triangle stays)
            key[pix] = k
            winner[pix] = s
            if last != batch_id:
                stamp[pix] = batch_id
                won[won_at] = pix
                won_at += 1
                if last < 0:
                    touched[touched_at] = pix
                    touched_at += 1
    return won_at, touched_at


@njit(cache=True, nogil=True, error_model="numpy", pipeline_class=NoArrayCopies)
def rasterize(lo_group, hi_group, indices, n_tri, xy, rec, rec_count, pieces, piece_start, px, py, pz, mats, extra_depth,
              first_seq, depth_test, width, height, band_shift, batch_id, clear_key, key, winner, stamp, won, won_start,
              won_count, touched, touched_start, touched_count):
    """Coverage, depth and the depth test of a batch's set-up triangles, draw by draw, band by
    band of each triangle (:func:`_raster_rows`).

    The pixels are ``len(won_start)`` groups of interleaved bands of ``2**band_shift`` rows
    (this call does groups ``lo_group .. hi_group - 1``, which other threads' calls do not
    touch); each group visits the draws in order, and each draw's triangles in order (its
    pieces of clipped triangles last, as in the reference).

    ``rec``, ``rec_count`` (B, C): :func:`setup_triangles` output; ``pieces`` (P, 8) int32 and
    ``piece_start`` (B + 1,): draw ``b``'s pieces are rows ``piece_start[b] ..
    piece_start[b+1]``; ``first_seq`` (B,) int64. ``key`` (H*W,) uint64 is the frame's key
    buffer, read only where ``stamp >= 0`` (elsewhere the pixel holds ``clear_key``: the
    buffers are not cleared, :func:`depth.clear_keys`); ``winner`` (H*W,) int32 the record
    that holds each pixel (see :func:`_record`); ``stamp`` (H*W,) int32 the last batch that won
    the pixel, -1 where none has yet. Pixels this batch wins are listed once each: group
    ``g``'s from ``won[won_start[g]]``, ``won_count[g]`` of them. Pixels won for the first time
    in the frame are listed in ``touched`` the same way, by the frame's groups
    (``len(touched_start)`` of them, the group of a pixel given by its row whatever
    ``len(won_start)`` is here).

    Two fragments with equal keys are pieces of one clipped triangle; the later piece wins, as
    it does in the reference when both arrive in one chunk (``fb.linear[pix] = ...`` keeps the
    last of repeated pixels).
    """
    n_groups = won_start.shape[0]
    n_batch, n_chunks = rec_count.shape
    n_vert = px.shape[0]
    n_mesh_rec = n_batch * n_tri
    n_bands = ((height - 1) >> band_shift) + 1
    band_rows = 1 << band_shift
    # the scratch, one array (each array type's allocation compiles apart): per band of rows,
    # its frame group and the first band at or below it that group g does (tables: an integer
    # division per triangle or pixel costs a dense mesh dearly); the columns and rows of a
    # triangle's fragments in a band
    n_list = band_rows * width
    scratch = np.empty(2 * n_bands + 2 * n_list, np.int64)
    frame_group, next_band = scratch[:n_bands], scratch[n_bands:2 * n_bands]
    cols, rows = scratch[2 * n_bands:2 * n_bands + n_list], scratch[2 * n_bands + n_list:]
    for band in range(n_bands):
        frame_group[band] = band % touched_start.shape[0]
    for g in range(lo_group, hi_group):
        for band in range(n_bands):
            next_band[band] = band + (g - band) % n_groups
        won_at = won_start[g]  # where the next pixel this group wins is listed
        for b in range(n_batch):
            n_items = n_chunks + 1
            for item in range(n_items):
                if item < n_chunks:  # the draw's mesh triangles, chunk by chunk
                    s_lo = b * n_tri + (item * n_tri) // n_chunks
                    s_hi = s_lo + rec_count[b, item]
                else:  # then its pieces
                    s_lo, s_hi = n_mesh_rec + piece_start[b], n_mesh_rec + piece_start[b + 1]
                for s in range(s_lo, s_hi):
                    i0, i1, i2, _, t = _record_of_draw(s, b, n_mesh_rec, n_tri, rec, indices, n_vert, pieces)
                    p0, p1, p2 = xy[i0], xy[i1], xy[i2]
                    x0, x1, y0, y1 = _box(p0, p1, p2, width, height)
                    row0 = max(y0, next_band[min(y0, height - 1) >> band_shift] << band_shift)  # this group's first row
                    if row0 > y1:  # (or an empty box)
                        continue
                    edges, area2 = _edges_and_area(p0, p1, p2)
                    depths = (0.0, 0.0, 0.0)
                    if depth_test:
                        depths = _corner_depths(i0, i1, i2, b, n_vert, px, py, pz, mats, extra_depth)
                    seq = np.uint64(first_seq[b] + t)
                    while row0 <= y1:  # this group's bands
                        band = row0 >> band_shift
                        gf = frame_group[band]
                        touched_at = touched_start[gf] + touched_count[gf]
                        won_at, touched_at = _raster_rows(
                            row0, min(row0 | (band_rows - 1), y1), x0, x1, edges, area2, depths, s, seq, depth_test,
                            width, batch_id, clear_key, key, winner, stamp, won, won_at, touched, touched_at, cols, rows)
                        touched_count[gf] = touched_at - touched_start[gf]
                        row0 = (band + n_groups) << band_shift
        won_count[g] = won_at - won_start[g]


# ---- stage 6: fragment shading of the pixels a batch won -----------------------------------


@njit(cache=True, inline="always")
def _normalize3(x, y, z):
    """Twin of ``vertex.normalize_rows`` for one float32 row."""
    length = np.sqrt((x * x + y * y) + z * z)
    return x / length, y / length, z / length


@njit(cache=True, inline="always")
def _varyings(v, n_vert, n_batch_vert, b, colors, normals, nms, extra_var):
    """v2fColor and v2fNormal of batch vertex ``v`` (of draw ``b``): a mesh vertex (``colors``
    as is, and the twin of ``vertex.transform_normals``) or one that clipping made."""
    if v < n_batch_vert:
        u = v - b * n_vert
        nm = nms[b]
        x, y, z = normals[u, 0], normals[u, 1], normals[u, 2]
        nx = (nm[0, 0] * x + nm[0, 1] * y) + nm[0, 2] * z
        ny = (nm[1, 0] * x + nm[1, 1] * y) + nm[1, 2] * z
        nz = (nm[2, 0] * x + nm[2, 1] * y) + nm[2, 2] * z
        nx, ny, nz = _normalize3(nx, ny, nz)
        return colors[u, 0], colors[u, 1], colors[u, 2], nx, ny, nz
    e = v - n_batch_vert
    return extra_var[e, 0], extra_var[e, 1], extra_var[e, 2], extra_var[e, 3], extra_var[e, 4], extra_var[e, 5]


@njit(cache=True, inline="always", error_model="numpy")
def fragment_colour(q0, q1, q2, v0, v1, v2, lit, light_dir, diffuse, ambient):
    """The clamped colour ``(r, g, b)`` float32 of one fragment: twin of the rest of
    ``shade.perspective_weights`` (``q / sum(q)``), ``shade.interpolate`` (``((p0 f0 + p1 f1) +
    p2 f2)``), ``shade.shade_lit`` (``lit``) or ``shade.shade_normals``, and ``output.clamp01``.

    ``q0, q1, q2`` float32: the screen weights times the corners' ``1/w``; ``v0, v1, v2``
    UniTuple(float32, 6): the corners' v2fColor and v2fNormal (:func:`_varyings`);
    ``light_dir``, ``diffuse``, ``ambient`` (3,) float32 (or UniTuple(float32, 3)).
    """
    total = (q0 + q1) + q2
    w0, w1, w2 = q0 / total, q1 / total, q2 / total
    nx = (w0 * v0[3] + w1 * v1[3]) + w2 * v2[3]
    ny = (w0 * v0[4] + w1 * v1[4]) + w2 * v2[4]
    nz = (w0 * v0[5] + w1 * v1[5]) + w2 * v2[5]
    nx, ny, nz = _normalize3(nx, ny, nz)
    if not lit:
        return clamp01(nx), clamp01(ny), clamp01(nz)
    cr = (w0 * v0[0] + w1 * v1[0]) + w2 * v2[0]
    cg = (w0 * v0[1] + w1 * v1[1]) + w2 * v2[1]
    cb = (w0 * v0[2] + w1 * v1[2]) + w2 * v2[2]
    n_dot_l = np_maximum(np.float32(0.0), (nx * light_dir[0] + ny * light_dir[1]) + nz * light_dir[2])
    return (clamp01((ambient[0] + n_dot_l * diffuse[0]) * cr), clamp01((ambient[1] + n_dot_l * diffuse[1]) * cg),
            clamp01((ambient[2] + n_dot_l * diffuse[2]) * cb))


#: Pixels shaded together by :func:`shade_pixels` (:func:`_shade_run`), at most.
SHADE_BLOCK = 64


@njit(cache=True, error_model="numpy")
def _run_fragment(pix, width, inv_width, a0, b0, c0, a1, b1, c1, a2, b2, c2, area2, iw0, iw1, iw2, v0, v1, v2, lit,
                  light_dir, diffuse, ambient):
    """The clamped colour of pixel ``pix`` (int64) of a triangle (its edges ``a, b, c``, its
    doubled area, its corners' ``1/w`` and varyings): twin of ``raster.barycentrics``, then
    :func:`fragment_colour`. Without branches: the pixel's row is ``pix * (1 / width)``
    rounded down, corrected by one where the product rounded across an integer. Compiled as
    a function (once per shader) and inlined by LLVM into its loop of :func:`_shade_run`
    (:func:`~softraster.backends.numba_passes.inline_into_callers`): Numba's inlining into
    each loop cost a quarter of ``shade_pixels``' compile."""
    inline_into_callers()
    row = np.int64(np.float64(pix) * inv_width)
    rest = pix - row * width
    row += np.int64(rest >= width) - np.int64(rest < 0)
    cx, cy = (pix - row * width) * ONE + HALF, row * ONE + HALF
    # raster.barycentrics, then shade.perspective_weights: q = f32(b) * (1/w)
    q0 = np.float32(np.float64(a0 * cx + b0 * cy + c0) / area2) * iw0
    q1 = np.float32(np.float64(a1 * cx + b1 * cy + c1) / area2) * iw1
    q2 = np.float32(np.float64(a2 * cx + b2 * cy + c2) / area2) * iw2
    return fragment_colour(q0, q1, q2, v0, v1, v2, lit, light_dir, diffuse, ambient)


@njit(cache=True, inline="always", error_model="numpy")
def _shade_run(won, j, n, width, a0, b0, c0, a1, b1, c1, a2, b2, c2, area2, iw0, iw1, iw2, v0, v1, v2, lit, light_dir,
               diffuse, ambient, out):
    """The clamped colours of pixels ``won[j:j + n]`` (int32, ``n <= SHADE_BLOCK``), all held
    by one triangle (see :func:`_run_fragment`), into ``out[:, :n]`` ((3, SHADE_BLOCK)
    float32): one loop per shader, without branches, which the compiler vectorises (the
    divisions and the square root dominate; :func:`_run_fragment` is compiled for each
    literal ``lit``, with its shader only). (Unsigned indices: no test for negative ones.)"""
    inv_width = 1.0 / width
    if lit:
        for k in range(n):
            out[0, k], out[1, k], out[2, k] = _run_fragment(
                np.int64(won[np.uint64(j + k)]), width, inv_width, a0, b0, c0, a1, b1, c1, a2, b2, c2, area2, iw0, iw1, iw2, v0,
                v1, v2, True, light_dir, diffuse, ambient)
    else:
        for k in range(n):
            out[0, k], out[1, k], out[2, k] = _run_fragment(
                np.int64(won[np.uint64(j + k)]), width, inv_width, a0, b0, c0, a1, b1, c1, a2, b2, c2, area2, iw0, iw1, iw2, v0,
                v1, v2, False, light_dir, diffuse, ambient)


@njit(cache=True, nogil=True, error_model="numpy", pipeline_class=NoArrayCopies)
def shade_pixels(lo_group, hi_group, indices, n_tri, xy, rec, pieces, winner, won, won_start, won_count, px, py, pz, mats,
                 extra_depth, width, colors, normals, nms, extra_var, lit, light_dir, diffuse, ambient, linear, srgb,
                 first, bounds, color):
    """Shade the pixels a batch won, each with the triangle that holds it: runs of pixels
    that follow each other in ``won`` held by one triangle (a triangle's pixels, in raster
    order) are shaded together, :data:`SHADE_BLOCK` at most (:func:`_shade_run`); the
    corners of the previous run's triangle are kept (a run ends at a block's end too).

    Twin of ``raster.barycentrics``, then :func:`fragment_colour`, followed by the
    reference's write ``fb.linear[pix] = ...`` and the output stage's ``output.encode`` of
    that colour (:func:`encode_channel`) into ``color[pix]``: a pixel a later batch wins
    again is shaded and encoded again, so the frame keeps its last winner's code, as it keeps
    its linear colour. (The reference's ``fb.primitive[pix] = seq`` is not written: the
    pixel's key holds ``seq``.) The fragment shader is a pure function of the winning
    fragment, so shading the final winners once gives what the reference's per-chunk
    shading leaves behind.

    ``colors``, ``normals`` (V, 3) float32 are the mesh's; ``nms`` (B, 3, 3) float32 the
    normal matrices; ``extra_var`` (E, 6) float32 the varyings of the vertices clipping made;
    ``lit`` (B,) bool: ``default.frag``, else the normals shader. ``linear`` (H*W, 3) float32
    and ``color`` (H*W, 3) uint8 are the frame's; ``srgb``, ``first``, ``bounds``: see
    :func:`encode_channel`. This call shades the pixels of groups ``lo_group .. hi_group - 1``
    (see :func:`rasterize`).
    """
    n_vert = px.shape[0]
    n_batch = mats.shape[0]
    n_batch_vert = n_batch * n_vert
    n_mesh_rec = n_batch * n_tri
    zero = np.float32(0.0)
    out = np.empty((3, SHADE_BLOCK), np.float32)
    out_bits = out.view(np.uint32)
    for g in range(lo_group, hi_group):
        # the winning record's corners and edges, as of the last run
        held = np.int64(-1)
        b = a0 = b0 = c0 = a1 = b1 = c1 = a2 = b2 = c2 = np.int64(0)
        area2 = 0.0
        iw0 = iw1 = iw2 = zero
        v0 = v1 = v2 = (zero, zero, zero, zero, zero, zero)
        j, end = won_start[g], won_start[g] + won_count[g]
        while j < end:
            s = np.int64(winner[won[j]])
            if s != held:
                held = s
                i0, i1, i2, b, _ = _record(s, n_mesh_rec, n_tri, rec, indices, n_vert, pieces)
                p0, p1, p2 = xy[i0], xy[i1], xy[i2]
                (a0, b0, c0, _, a1, b1, c1, _, a2, b2, c2, _), area2 = _edges_and_area(p0, p1, p2)
                iw0 = window_depth(i0, b, n_vert, px, py, pz, mats, extra_depth)[1]
                iw1 = window_depth(i1, b, n_vert, px, py, pz, mats, extra_depth)[1]
                iw2 = window_depth(i2, b, n_vert, px, py, pz, mats, extra_depth)[1]
                v0 = _varyings(i0, n_vert, n_batch_vert, b, colors, normals, nms, extra_var)
                v1 = _varyings(i1, n_vert, n_batch_vert, b, colors, normals, nms, extra_var)
                v2 = _varyings(i2, n_vert, n_batch_vert, b, colors, normals, nms, extra_var)
            n = 1
            n_max = min(SHADE_BLOCK, end - j)
            while n < n_max and winner[won[j + n]] == s:
                n += 1
            _shade_run(won, j, n, width, a0, b0, c0, a1, b1, c1, a2, b2, c2, area2, iw0, iw1, iw2, v0, v1, v2, lit[b],
                       light_dir, diffuse, ambient, out)
            for k in range(n):
                pix = won[j + k]
                for c in range(3):
                    linear[pix, c] = out[c, k]
                    color[pix, c] = encode_channel(out[c, k], out_bits[c, k], srgb, first, bounds)
            j += n


# ---- output --------------------------------------------------------------------------------

#: float32 bit patterns per bucket of ``output.srgb_buckets`` (the sign, exponent and 7 bits
#: of the mantissa pick the bucket).
_BUCKET_SHIFT = np.uint32(output.BUCKET_SHIFT)
_ABS_MASK = np.uint32(0x7FFFFFFF)


@njit(cache=True, inline="always")
def encode_channel(c, c_bits, srgb, first, bounds):
    """Twin of ``output.encode`` for one clamped float32 channel ``c`` (``c_bits``: its bit
    pattern, ``uint32``): the 8-bit code, sRGB by ``output.srgb_buckets`` (``first``,
    ``bounds``: ``output.SRGB_BUCKETS``), else ``floor(c * 255 + 0.5)`` in float64."""
    if srgb:
        code = first[(c_bits & _ABS_MASK) >> _BUCKET_SHIFT]  # (-0.0 is in bucket 0)
        if bounds[code] <= np.float64(c):
            code += 1
        return np.uint8(code)
    return np.uint8(np.floor(np.float64(c) * 255.0 + 0.5))


@njit(cache=True, nogil=True)
def fill_color(lo_group, hi_group, n_groups, words, p0, p1, p2, width, height, band_shift):
    """The clear colour image's rows of groups ``lo_group .. hi_group - 1`` of ``n_groups``
    (group ``g``: the bands of ``2**band_shift`` rows ``g, g + n_groups, ...``, as in
    :func:`rasterize`): twin of ``render.filled_rows`` for ``(H*W, 3) uint8`` rows, on the
    image's bytes as ``uint64`` ``words`` (8 pixels are the 3 words ``p0, p1, p2``; the last
    word's bytes past the image are written too). ``band_shift >= 3``: each band starts on a
    word and on a pixel whose index is a multiple of 8. Word stores: several times faster than
    byte stores."""
    n_bands = ((height - 1) >> band_shift) + 1
    m = words.shape[0]
    for g in range(lo_group, hi_group):
        for band in range(g, n_bands, n_groups):
            i = 3 * width * (band << band_shift) // 8
            end = min(3 * width * ((band + 1) << band_shift) // 8, m)
            while i + 3 <= end:
                words[i], words[i + 1], words[i + 2] = p0, p1, p2
                i += 3
            if i < end:
                words[i] = p0
            if i + 1 < end:
                words[i + 1] = p1


@njit(cache=True, nogil=True)
def finish_pixels(touched, linear, key, stamp, touched_out, linear_out, key_out):
    """The output stage's copies of the pixels a frame's triangles wrote in one group of rows
    (their colour codes are written where they are shaded, :func:`shade_pixels`): each pixel
    of ``touched`` (N,) int32 (see :func:`rasterize`), and its ``linear`` (H*W, 3) float32 and
    ``key`` (H*W,) uint64, go to entry ``i`` of ``touched_out`` (N,) int32, ``linear_out``
    (N, 3) and ``key_out`` (N,); the pixel's ``stamp`` is set back to -1 (the buffers' state
    between renders).
    """
    for i in range(touched.shape[0]):
        p = touched[i]
        touched_out[i] = p
        for k in range(3):
            linear_out[i, k] = linear[p, k]
        key_out[i] = key[p]
        stamp[p] = -1


#: The kernels the backend calls on every render (and :func:`setup_pieces`, when a triangle is
#: clipped, :data:`SPLIT_KERNELS` for batches of few draws on several threads); the others are
#: compiled into them.
KERNELS = (position_columns, draw_stages, rasterize, shade_pixels, fill_color, finish_pixels)
SPLIT_KERNELS = (vertex_stage, setup_triangles)

# each kernel's disk cache follows the helpers and constants it is compiled from, in any module
key_on_dependencies(globals())
