"""Compiled twins of :mod:`softraster.tolerance`'s tolerant rasterization and its two passes.

Every kernel names the NumPy function it is the twin of and computes the same bits, under
the rules of :mod:`softraster.backends.numba_kernels` (float64 where the definition computes
float64, its operation order, no ``fastmath``, ``error_model="numpy"``, NumPy's
``minimum`` / ``maximum`` for the ``ufunc.at`` reductions). Fragments come out in the
definition's order (triangle after triangle, row after row, column after column), so that
every per-pixel reduction sees them in the same order.

One draw's triangles at a time: :func:`uncertain_triangles` sets up the tolerant pass
(the cheap test first: a triangle whose widened box holds no pixel centre costs its corner
loads, its area and, when its facing is sure, its three edges' keys, streamed past the
few that :func:`shared_edges` asks about), :func:`tolerant_fragments` rasterizes them with their slack. The
passes then run on the stored fragments (:func:`pass1_blockers`, :func:`candidates`,
:func:`pass2_accumulate`): neither pass redoes the geometry. Every kernel releases the GIL
(``nogil``) and has one signature (its arrays have one dtype each).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..pipeline.setup import HALF, ONE, SUBPIXEL_BITS
from .numba_kernels import _doubled_area, _edge, np_maximum
from .numba_cache import key_on_dependencies

#: flag bits of :func:`uncertain_triangles`' ``flags``
FRONT, SURE_FACING, WIDE = 1, 2, 4
_OFF = 1 << 26  # as tolerance._shared_edges: corners lie within +-2**26 fixed-point steps
_MIX = np.uint64(0x9E3779B97F4A7C15)
_U27 = np.uint64(27)
_EMPTY = np.uint64(0)


@njit(cache=True, inline="always")
def _np_minimum(a, b):
    """``np.minimum(a, b)`` for scalars (NaN propagates; of equal values, the second)."""
    if a < b or a != a:
        return a
    return b


@njit(cache=True, inline="always")
def _first_centre(lo):
    """``setup.centre_range``'s first index, unclamped: ``ceil((lo - HALF) / ONE)``."""
    return -((HALF - lo) >> SUBPIXEL_BITS)


@njit(cache=True, inline="always")
def _last_centre(hi):
    return (hi - HALF) >> SUBPIXEL_BITS


@njit(cache=True, inline="always")
def _point(px, py):
    """``tolerance._shared_edges``' ``point``: a corner's 54-bit key."""
    return (np.uint64(px + _OFF) << _U27) | np.uint64(py + _OFF)


@njit(cache=True, inline="always")
def _edge_key(xs, ys, xe, ye):
    """``start * mix ^ end`` of ``tolerance._shared_edges`` (wrapping uint64 arithmetic)."""
    return _point(xs, ys) * _MIX ^ _point(xe, ye)


@njit(cache=True, inline="always")
def _slot(key, mask):
    return (key ^ (key >> np.uint64(29))) & mask


@njit(cache=True, inline="always")
def _find(table, k):
    """Slot of key ``k`` in an open-addressing ``table`` (uint64; slot value 0: empty, so key 0
    is kept aside by the caller), or the empty slot where it would go."""
    mask = np.uint64(table.shape[0] - 1)
    s = _slot(k, mask)
    while table[s] != _EMPTY and table[s] != k:
        s = (s + np.uint64(1)) & mask
    return s


@njit(cache=True, nogil=True, error_model="numpy")
def uncertain_triangles(x_fix, y_fix, valid, tri, clipped, width, height, cull_back_faces, delta_in, delta_out,
                        src_out, tri_out, x_out, y_out, area2_out, bbox_out, delta_out_px, flags_out,
                        shared_out):
    """Twin of ``tolerance._uncertain_triangles`` (with its :func:`shared_edges`).

    ``x_fix, y_fix`` (V,) int64, ``valid`` (V,) bool: the draw's window vertices; ``tri``
    (T, 3) int64, ``clipped`` (T,) bool: its triangles; ``delta_in`` / ``delta_out``: the
    margin in fixed point, ``margin_px * ONE`` and ``(margin_px + CLIP_SLACK_PX) * ONE``.
    Writes the triangles whose widened box holds a pixel centre, in order, into the first
    ``n`` rows of the outputs (each ``(T, ...)``): ``src_out`` the row in ``tri``, corners swapped as ``setup.swap_corners``
    does (``tri_out``, ``x_out``, ``y_out`` int64), ``area2_out`` (> 0), ``bbox_out`` (T, 4),
    ``delta_out_px`` float64, ``flags_out`` uint8 (:data:`FRONT`, :data:`SURE_FACING`,
    :data:`WIDE`) and ``shared_out`` (T, 3) bool. Returns ``n``.
    """
    n_tri = tri.shape[0]
    reach_in = np.int64(np.ceil(3 * delta_in))
    reach_out = np.int64(np.ceil(3 * delta_out))
    w_fix, h_fix = width * ONE, height * ONE
    back = np.empty(3 * n_tri, np.uint64)  # reversed edges of the kept triangles of sure facing
    # (int64 from the start: a literal 0 would have Numba type, and compile, shared_edges once
    # more for the literal while it infers the loop's types)
    n_back = np.int64(0)
    n = np.int64(0)
    for t in range(n_tri):
        i0, i1, i2 = tri[t, 0], tri[t, 1], tri[t, 2]
        if not (valid[i0] and valid[i1] and valid[i2]):
            continue
        x0, x1, x2 = x_fix[i0], x_fix[i1], x_fix[i2]
        y0, y1, y2 = y_fix[i0], y_fix[i1], y_fix[i2]
        area2 = _doubled_area(x0, y0, x1, y1, x2, y2)
        if area2 == 0:
            continue
        outside = (x0 < 0 or x0 > w_fix or y0 < 0 or y0 > h_fix or x1 < 0 or x1 > w_fix or y1 < 0 or y1 > h_fix
                   or x2 < 0 or x2 > w_fix or y2 < 0 or y2 > h_fix)
        wide = clipped[t] or outside
        delta = delta_out if wide else delta_in
        perimeter1 = (abs(x1 - x0) + abs(x2 - x1) + abs(x0 - x2)) + (abs(y1 - y0) + abs(y2 - y1) + abs(y0 - y2))
        sure_facing = abs(area2) > 2 * delta * perimeter1
        front = area2 < 0
        if cull_back_faces and not (front or not sure_facing):  # a back face of sure facing
            continue
        if front:  # setup.swap_corners
            i1, i2, x1, x2, y1, y2 = i2, i1, x2, x1, y2, y1
        if sure_facing:  # its edges, run backwards, as tolerance._shared_edges keys them
            back[n_back] = _edge_key(x2, y2, x1, y1)
            back[n_back + 1] = _edge_key(x0, y0, x2, y2)
            back[n_back + 2] = _edge_key(x1, y1, x0, y0)
            n_back += 3
        reach = reach_out if wide else reach_in
        bx0 = max(_first_centre(min(min(x0, x1), x2) - reach), 0)
        bx1 = min(_last_centre(max(max(x0, x1), x2) + reach), width - 1)
        if bx0 > bx1:
            continue
        by0 = max(_first_centre(min(min(y0, y1), y2) - reach), 0)
        by1 = min(_last_centre(max(max(y0, y1), y2) + reach), height - 1)
        if by0 > by1:
            continue
        src_out[n] = t
        tri_out[n, 0], tri_out[n, 1], tri_out[n, 2] = i0, i1, i2
        x_out[n, 0], x_out[n, 1], x_out[n, 2] = x0, x1, x2
        y_out[n, 0], y_out[n, 1], y_out[n, 2] = y0, y1, y2
        area2_out[n] = abs(area2)
        bbox_out[n, 0], bbox_out[n, 1], bbox_out[n, 2], bbox_out[n, 3] = bx0, bx1, by0, by1
        delta_out_px[n] = delta
        flags_out[n] = (FRONT if front else 0) | (SURE_FACING if sure_facing else 0) | (WIDE if wide else 0)
        n += 1
    shared_edges(back, n_back, x_out, y_out, flags_out, n, shared_out)
    return n


@njit(cache=True, error_model="numpy")
def shared_edges(back, n_back, x, y, flags, n, shared):
    """Twin of ``tolerance._shared_edges``: ``shared[t, i]`` for the first ``n`` triangles
    (``x``, ``y`` (T, 3) int64 corners): edge ``i`` of a triangle of sure facing is, by its
    64-bit key, among ``back[:n_back]`` (every kept triangle of sure facing's edges run the
    other way, whether or not its box holds a centre). The set held is that of the few
    keys asked about (it stays in cache); the many others are streamed past it."""
    size = 16
    while size < 6 * n:
        size *= 2
    table = np.zeros(size, np.uint64)
    found = np.zeros(size, np.bool_)
    # a bit per key asked about (of 8 to 32 times as many bits), tested before the table: most
    # keys streamed past are not asked about, and miss in a few kilobytes
    n_bits = 1 << 12
    while n_bits < 16 * size:
        n_bits *= 2
    bits = np.zeros(n_bits >> 6, np.uint64)
    bit_mask = np.uint64(n_bits - 1)
    zero_asked, zero_found = False, False
    for t in range(n):
        if flags[t] & SURE_FACING:
            for i in range(3):
                s, e = (i + 1) % 3, (i + 2) % 3
                k = _edge_key(x[t, s], y[t, s], x[t, e], y[t, e])
                b = (k >> np.uint64(32)) & bit_mask
                bits[b >> np.uint64(6)] |= np.uint64(1) << (b & np.uint64(63))
                if k == _EMPTY:
                    zero_asked = True
                else:
                    table[_find(table, k)] = k
    if n > 0:
        for j in range(n_back):
            k = back[j]
            b = (k >> np.uint64(32)) & bit_mask
            if not (bits[b >> np.uint64(6)] >> (b & np.uint64(63))) & np.uint64(1):
                continue
            if k == _EMPTY:
                zero_found = zero_asked
            else:
                slot = _find(table, k)
                if table[slot] == k:
                    found[slot] = True
    for t in range(n):
        for i in range(3):
            shared[t, i] = False
            if flags[t] & SURE_FACING:
                s, e = (i + 1) % 3, (i + 2) % 3
                k = _edge_key(x[t, s], y[t, s], x[t, e], y[t, e])
                shared[t, i] = zero_found if k == _EMPTY else found[_find(table, k)]


@njit(cache=True, inline="always")
def _row_span(a, b, c, bias, x0, x1, py):
    """``raster._row_columns`` for one row of one triangle: the first and last column whose
    centre every edge admits (``E + bias >= 0``), within ``x0 .. x1``."""
    first, last = x0, x1
    cy = py * ONE + HALF
    for i in range(3):
        need = -(b[i] * cy + c[i] + bias[i] + a[i] * HALF)
        q = a[i] * ONE
        if q > 0:
            first = max(first, -((-need) // q))
        elif q < 0:
            last = min(last, need // q)
        elif need > 0:
            first = max(first, x1 + 1)
    return first, last


@njit(cache=True, nogil=True, error_model="numpy")
def tolerant_fragments(x, y, tri, area2, bbox, delta, flags, shared, z_win, n, width, delta_in, interp_reach,
                       depth_slack, a_out, b_out, reach_out, z_slack_out):
    """Twin of ``tolerance._fragments``' per-draw work (``setup.edge_coefficients`` with
    llvmpipe's tie rule, the slack, ``raster.rasterize`` with it, ``sure`` and ``blocks``,
    the window depth) for the first ``n`` triangles that :func:`uncertain_triangles` wrote.

    Writes per triangle ``a_out``, ``b_out`` (T, 3) int64 (edge coefficients),
    ``reach_out`` (the attribute planes' reach, fixed point) and ``z_slack_out`` float64.
    Returns the fragments ``(ftri (F,) int64, pix (F,) int64, edge (F, 3) int64, sure (F,)
    bool, blocks (F,) bool, z (F,) float64)``, in the definition's order.
    """
    c_all = np.empty((n, 3), np.int64)
    bias_all = np.empty((n, 3), np.int64)
    slack_all = np.empty((n, 3), np.int64)
    total = 0
    for t in range(n):
        for i in range(3):  # edge i runs from corner i+1 to corner i+2
            s, e = (i + 1) % 3, (i + 2) % 3
            a, b, c, bias = _edge(x[t, s], y[t, s], x[t, e], y[t, e])
            a_out[t, i], b_out[t, i], c_all[t, i] = a, b, c
            slack = np.int64(np.ceil(3 * delta[t] * (abs(a) + abs(b))))
            slack_all[t, i] = slack
            bias_all[t, i] = bias + slack
        reach_out[t] = interp_reach + (delta[t] - delta_in)
        z0, z1, z2 = np.float64(z_win[tri[t, 0]]), np.float64(z_win[tri[t, 1]]), np.float64(z_win[tri[t, 2]])
        za = a_out[t, 0] * z0 + a_out[t, 1] * z1 + a_out[t, 2] * z2
        zb = b_out[t, 0] * z0 + b_out[t, 1] * z1 + b_out[t, 2] * z2
        grad = (abs(za) + abs(zb)) / area2[t]
        z_slack_out[t] = depth_slack + 2 * delta[t] * grad
        for py in range(bbox[t, 2], bbox[t, 3] + 1):
            first, last = _row_span(a_out[t], b_out[t], c_all[t], bias_all[t], bbox[t, 0], bbox[t, 1], py)
            if last >= first:
                total += last - first + 1
    ftri = np.empty(total, np.int64)
    pix = np.empty(total, np.int64)
    edge = np.empty((total, 3), np.int64)
    sure = np.empty(total, np.bool_)
    blocks = np.empty(total, np.bool_)
    z = np.empty(total, np.float64)
    f = 0
    for t in range(n):
        a, b, c = a_out[t], b_out[t], c_all[t]
        sure_facing = (flags[t] & SURE_FACING) != 0
        area = np.float64(area2[t])
        z0, z1, z2 = z_win[tri[t, 0]], z_win[tri[t, 1]], z_win[tri[t, 2]]
        for py in range(bbox[t, 2], bbox[t, 3] + 1):
            first, last = _row_span(a, b, c, bias_all[t], bbox[t, 0], bbox[t, 1], py)
            cy = py * ONE + HALF
            for px in range(first, last + 1):
                cx = px * ONE + HALF
                inside, n_near, near_unshared = True, 0, False
                for i in range(3):
                    ei = a[i] * cx + b[i] * cy + c[i]
                    edge[f, i] = ei
                    inside = inside and ei >= 0
                    if not ei - slack_all[t, i] > 0:  # near edge i
                        n_near += 1
                        near_unshared = near_unshared or not shared[t, i]
                ftri[f] = t
                pix[f] = py * width + px
                s = sure_facing and n_near == 0
                sure[f] = s
                blocks[f] = s or (sure_facing and inside and n_near == 1 and not near_unshared)
                b0, b1, b2 = edge[f, 0] / area, edge[f, 1] / area, edge[f, 2] / area
                z[f] = b0 * np.float64(z0) + b1 * np.float64(z1) + b2 * np.float64(z2)
                f += 1
    return ftri, pix, edge, sure, blocks, z


@njit(cache=True, nogil=True)
def used_corners(tri, n, n_vertices):
    """``np.unique(tri[:n], return_inverse=True)``: the vertices ``(L,) int64`` the first
    ``n`` triangles use, ascending, and ``tri[:n]`` renumbered into them ``(n, 3) int64``."""
    number = np.zeros(n_vertices, np.int64)
    for t in range(n):
        for i in range(3):
            number[tri[t, i]] = 1
    n_used = 0
    for v in range(n_vertices):
        if number[v]:
            number[v] = n_used
            n_used += 1
    used = np.empty(n_used, np.int64)
    local = np.empty((n, 3), np.int64)
    for t in range(n):
        for i in range(3):
            local[t, i] = number[tri[t, i]]
            used[local[t, i]] = tri[t, i]
    return used, local


@njit(cache=True, nogil=True, error_model="numpy")
def pass1_blockers(ftri, pix, sure, blocks, z, z_slack, seq, depth_test, paired, blocker_z, farthest_z, blocker_s,
                   farthest_s):
    """Twin of ``compute_tolerance``'s pass 1 on one draw's fragments: ``paired`` where a
    pair of neighbours must draw, the nearest sure and farthest unsure key per pixel
    (depth test: ``z + z_slack``, into ``blocker_z`` / ``farthest_z``; else the submission
    index ``seq``, latest sure and earliest unsure, into ``blocker_s`` / ``farthest_s``)."""
    for f in range(pix.shape[0]):
        p, t = pix[f], ftri[f]
        if blocks[f] and not sure[f]:
            paired[p] = True
        if depth_test:
            key = z[f] + z_slack[t]
            if sure[f]:
                blocker_z[p] = _np_minimum(blocker_z[p], key)
            else:
                farthest_z[p] = np_maximum(farthest_z[p], key)
        else:
            key_s = seq[t]
            if sure[f]:
                blocker_s[p] = max(blocker_s[p], key_s)
            else:
                farthest_s[p] = min(farthest_s[p], key_s)


@njit(cache=True, nogil=True, error_model="numpy")
def candidates(ftri, pix, z, z_slack, seq, depth_test, blocker_z, blocker_s):
    """Twin of ``compute_tolerance``'s pass-2 selection: ``(C,) int64`` indices of the
    fragments that the blocker does not certainly hide, in order."""
    out = np.empty(pix.shape[0], np.int64)
    n = 0
    for f in range(pix.shape[0]):
        t = ftri[f]
        if depth_test:
            keep = z[f] - z_slack[t] <= blocker_z[pix[f]]
        else:
            keep = seq[t] >= blocker_s[pix[f]]
        if keep:
            out[n] = f
            n += 1
    return out[:n]


@njit(cache=True, nogil=True, error_model="numpy")
def resolve_pairs(paired, depth_test, blocker_z, farthest_z, blocker_s, farthest_s):
    """Twin of ``tolerance._resolve_pairs``: where ``paired``, the farthest unsure key blocks
    if it blocks less (depth test off: the earliest submission), in place."""
    for p in range(paired.shape[0]):
        if paired[p]:
            if depth_test:
                blocker_z[p] = _np_minimum(blocker_z[p], farthest_z[p])
            else:
                blocker_s[p] = max(blocker_s[p], farthest_s[p])


@njit(cache=True, nogil=True, error_model="numpy")
def pass2_accumulate(pix, sure, umin, umax, interp, edge_flag, slot, n_slots, span_lo, span_hi, reason, n_sure):
    """Twin of ``compute_tolerance``'s pass-2 accumulation for candidates ``pix`` (C,)
    int64 with ``sure`` (C,) bool and codes ``umin``, ``umax`` (C, 3) float64: the spans
    (the definition's ``lo`` / ``hi``, ``inf`` / ``-inf`` where no candidate came) of the
    pixels candidates reach, in rows ``slot[p]`` (N,) int32 of ``span_lo`` / ``span_hi``
    (a new pixel takes row ``n_slots[0]``); ``reason`` (N,) uint8 (``interp``,
    ``edge_flag``: the INTERP and EDGE bits), ``n_sure`` (N,) int32."""
    for k in range(pix.shape[0]):
        p = pix[k]
        s = slot[p]
        if s < 0:
            s = slot[p] = n_slots[0]
            n_slots[0] += 1
            for ch in range(3):
                span_lo[s, ch], span_hi[s, ch] = np.inf, -np.inf
        spread = False
        for ch in range(3):
            span_lo[s, ch] = _np_minimum(span_lo[s, ch], umin[k, ch])
            span_hi[s, ch] = np_maximum(span_hi[s, ch], umax[k, ch])
            spread = spread or umax[k, ch] - umin[k, ch] > 0.5
        if spread:
            reason[p] |= interp
        if sure[k]:
            n_sure[p] += 1
        else:
            reason[p] |= edge_flag


@njit(cache=True, nogil=True, error_model="numpy")
def finish_bounds(lo_item, hi_item, slot, span_lo, span_hi, reason, n_sure, depth_test, blocker_z, blocker_s, clear,
                  depth_flag, allowance, lower, upper):
    """Twin of ``tolerance._finish`` on pixels ``lo_item .. hi_item`` (spans as
    :func:`pass2_accumulate` keeps them): the DEPTH bit (``depth_flag``) where several sure
    candidates meet (depth test on), the clear codes ``clear`` (3,) float64 where nothing
    must be drawn, and ``lower`` / ``upper`` (N, 3) uint8: ``ceil(lo - allowance)`` and
    ``floor(hi + allowance)`` clipped to 0..255 (the spans are finite or, where no
    candidate came, +-inf)."""
    for p in range(lo_item, hi_item):
        if depth_test:
            if n_sure[p] > 1:
                reason[p] |= depth_flag
            unblocked = not np.isfinite(blocker_z[p])
        else:
            unblocked = blocker_s[p] < 0
        s = slot[p]
        for ch in range(3):
            a, b = (span_lo[s, ch], span_hi[s, ch]) if s >= 0 else (np.inf, -np.inf)
            if unblocked:
                a, b = _np_minimum(a, clear[ch]), np_maximum(b, clear[ch])
            lower[p, ch] = np.uint8(min(max(np.ceil(a - allowance), 0.0), 255.0))
            upper[p, ch] = np.uint8(min(max(np.floor(b + allowance), 0.0), 255.0))


KERNELS = (uncertain_triangles, tolerant_fragments, used_corners, pass1_blockers, resolve_pairs, candidates,
           pass2_accumulate, finish_bounds)

# each kernel's disk cache follows the helpers and constants it is compiled from, in any module
key_on_dependencies(globals())
