"""Numba twin of the bounds' candidate shading, :func:`softraster.tolerance._code_range`.

For each candidate fragment the reference shades the centre with several sets of
barycentrics (the sample jittered, float corners, every snapping another implementation may
reach) and keeps, per channel, the least and greatest *unrounded* 8-bit code
(``output.exact_codes``). The kernels here do the same arithmetic in the same float32 /
float64 order (see :mod:`softraster.backends.numba_kernels` for the rules), with one
difference of form: they return the clamped **linear colours** whose codes are the least
and greatest, and :func:`code_range` converts those with ``output.exact_codes`` itself.

Why: with sRGB, ``exact_codes`` calls ``np.power`` on float64, and NumPy's ``power`` may be a
vector library's (SVML on AVX-512 machines) that differs from libm's ``pow`` -- what Numba
calls -- in the last bit (on 5 % of the float32 values in [0.0031308, 1] on this project's
machine). So no compiled code gives those codes bit for bit. But the exact code is a strictly
increasing function of the float32 colour, except across the sRGB formula's branch point,
where it steps *down* by 6.5e-6 codes: a few float32 colours each side of it are out of
order. The kernels compare colours by :func:`code_key`, the colour itself with those few
relabelled (:func:`knee_keys`, from NumPy's own codes), which orders exactly as
``exact_codes`` does; so the least code is ``exact_codes`` of the colour kept, the same bits
as the reference's running ``np.minimum``, and no ``pow`` is evaluated per fragment.

Ties: ``np.minimum(held, new)`` and ``np.maximum`` return ``new`` when the two are equal
(visible only as the sign of a zero: the normals shader gives ``-0.0``); the kernels keep the
newer colour on equal keys and visit the barycentrics in the reference's order.

Only the seed's shaders (``Draw.seed_shader``): callers fall back to the reference for the
others, as the Numba renderer does.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit

from ..pipeline import output
from ..tolerance import VIEWPORT_ROUNDING
from .numba_kernels import fragment_colour
from .numba_cache import key_on_dependencies
from .numba_passes import NoArrayCopies, inline_into_callers

F32 = np.float32
#: The sRGB formula's branch point (``output.linear_to_srgb``).
_SRGB_KNEE = 0.0031308
#: jittered samples, in the reference's order (``_code_range``)
_JITTER = ((0, 0), (1, 1), (1, -1), (-1, 1), (-1, -1))


@lru_cache(maxsize=2)
def knee_keys(srgb: bool) -> np.ndarray:
    """``(2, K) float32``: the colours (row 0, ascending, consecutive float32) whose exact
    codes are out of order with their neighbours', and the key (row 1) each compares by:
    the colours of the same span, relabelled in the order of their codes. Empty without sRGB.

    Found from ``output.exact_codes`` itself (NumPy's ``pow``, whichever it is), among 64
    float32 each side of the branch point; outside the span the codes increase with the
    colour (checked here; :mod:`tests.test_numba_code_range` checks every float32 sample).
    """
    if not srgb:
        return np.zeros((2, 0), F32)
    # the first float32 on the power branch, and 64 colours each side
    knee = int(F32(_SRGB_KNEE).view(np.uint32))
    knee += int(np.float64(F32(_SRGB_KNEE)) < _SRGB_KNEE)
    colours = np.arange(knee - 64, knee + 64, dtype=np.uint32).view(F32)
    codes = output.exact_codes(colours, True)
    first = int(np.argmax(codes >= codes[64]))  # the first linear-branch colour coded above the knee's
    last = 63 + int(np.flatnonzero(codes[64:] <= codes[63])[-1]) + 1  # the last power-branch one coded below
    span = slice(first, last + 1)
    ordered = np.concatenate([codes[:first], np.sort(codes[span]), codes[last + 1:]])
    if first == 0 or last == colours.size - 1 or np.any(np.diff(ordered) <= 0):
        raise RuntimeError("knee_keys: the sRGB codes are out of order beyond the span searched")
    keys = np.empty(last + 1 - first, F32)
    keys[np.argsort(codes[span], kind="stable")] = colours[span]
    return np.stack([colours[span], keys])


@njit(cache=True, inline="always")
def code_key(c, knee):
    """``float32`` key of a clamped colour ``c`` that orders as ``output.exact_codes`` does:
    ``c`` itself, or its relabelling in ``knee`` (:func:`knee_keys`)."""
    n = knee.shape[1]
    if n > 0 and knee[0, 0] <= c <= knee[0, n - 1]:
        for j in range(n):
            if knee[0, j] == c:
                return knee[1, j]
    return c


@njit(cache=True, inline="always")
def _keep(c, knee, k_lo, c_lo, k_hi, c_hi):
    """One channel of ``widen``'s ``np.minimum`` / ``np.maximum`` (the newer wins a tie)."""
    k = code_key(c, knee)
    if k <= k_lo:
        k_lo, c_lo = k, c
    if k >= k_hi:
        k_hi, c_hi = k, c
    return k_lo, c_lo, k_hi, c_hi


@njit(cache=True, error_model="numpy")
def shade_candidate(b0, b1, b2, iw, v0, v1, v2, lit, light_dir, diffuse, ambient):
    """Clamped colour ``(r, g, b)`` float32 of one fragment with screen weights ``b0, b1, b2``
    (float64): twin of ``widen``'s ``np.nan_to_num``, ``shade.perspective_weights``,
    ``shade.interpolate``, the seed's fragment shaders (``shade.shade_lit`` /
    ``shade.shade_normals``, ``render.fragment_shader``) and ``output.clamp01``.

    ``iw`` UniTuple(float32, 3): the corners' ``1/w``; ``v0, v1, v2`` UniTuple(float32, 6):
    their v2fColor and v2fNormal; ``light_dir``, ``diffuse``, ``ambient`` UniTuple(float32, 3)
    (the rows of :func:`light_rows`). (``nan_to_num`` turns inf into the largest float64, which
    the float32 cast turns back into inf: only NaN needs handling.) Compiled as a function
    and inlined by LLVM into :func:`colour_range_kernel`'s shading loop
    (:func:`~softraster.backends.numba_passes.inline_into_callers`: its compile 0.4 s shorter
    than Numba's inlining, the same speed).
    """
    inline_into_callers()
    if b0 != b0:
        b0 = 0.0
    if b1 != b1:
        b1 = 0.0
    if b2 != b2:
        b2 = 0.0
    # shade.perspective_weights' q = f32(b) * (1/w), then the shared rest of the shading
    q0 = np.float32(b0) * iw[0]
    q1 = np.float32(b1) * iw[1]
    q2 = np.float32(b2) * iw[2]
    return fragment_colour(q0, q1, q2, v0, v1, v2, lit, light_dir, diffuse, ambient)


@njit(cache=True, inline="always", error_model="numpy")
def point_barycentrics(px, py, x0, x1, x2, y0, y1, y2):
    """Twin of ``raster.point_barycentrics`` for one point (float64 throughout): a zero-area
    triangle gives non-finite weights, as there."""
    area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    b1 = ((px - x0) * (y2 - y0) - (py - y0) * (x2 - x0)) / area
    b2 = ((x1 - x0) * (py - y0) - (y1 - y0) * (px - x0)) / area
    return 1.0 - b1 - b2, b1, b2


@njit(cache=True, inline="always")
def snap_choices(c_win, half, grid):
    """Twin of ``tolerance._snap_choices`` for one float32 window coordinate (``half``: W/2
    or H/2, ``grid``: ``2**subpixel_bits``, float64): ``(first, second, both)``."""
    c = np.float64(c_win)
    scaled = c * grid
    below = np.floor(scaled)
    reach = VIEWPORT_ROUNDING * (abs(c - half) + abs(c)) * grid
    both = abs(scaled - below - 0.5) <= reach
    first = (below if both else np.rint(scaled)) / grid
    return first, (below + 1) / grid, both


@njit(cache=True, inline="always")
def _keep3(r, g, bl, knee, held):
    """:func:`_keep` of a colour's three channels; ``held`` is ``(k_lo, c_lo, k_hi, c_hi)`` of
    r, g and b in turn."""
    return (_keep(r, knee, held[0], held[1], held[2], held[3]) + _keep(g, knee, held[4], held[5], held[6], held[7])
            + _keep(bl, knee, held[8], held[9], held[10], held[11]))


#: weights of a candidate shaded for every fragment: the 5 jittered samples, the float corners
_FIXED = 6
#: weights a candidate can have: the fixed ones, and one per snapping (2**6 at most)
_ROWS = _FIXED + 64
#: candidates shaded together by :func:`colour_range_kernel` (all their weights in one
#: vectorised loop)
_BLOCK = 64
_INF = np.float32(np.inf)
_ZERO = np.float32(0.0)
#: ``held`` before anything is kept: ``(k_lo, c_lo, k_hi, c_hi)`` of r, g and b
_EMPTY = (_INF, _ZERO, -_INF, _ZERO, _INF, _ZERO, -_INF, _ZERO, _INF, _ZERO, -_INF, _ZERO)


@njit(cache=True, inline="always", error_model="numpy")
def _fixed_weights(j, px, py, edge, a, b, reach, area2, xw, yw, height):
    """Screen weights ``j`` (0-4: the reference's triangle with the sample jittered, as
    ``_code_range`` orders them; 5: the float corners, the centre in pixels, image
    orientation; non-finite there for a degenerate triangle) of one candidate, float64."""
    if j < 5:
        sx, sy = _JITTER[j]
        area = np.float64(area2)
        return ((np.float64(edge[0]) + np.float64(a[0] * sx + b[0] * sy) * reach) / area,
                (np.float64(edge[1]) + np.float64(a[1] * sx + b[1] * sy) * reach) / area,
                (np.float64(edge[2]) + np.float64(a[2] * sx + b[2] * sy) * reach) / area)
    hf = np.float64(height)
    return point_barycentrics(np.float64(px) + 0.5, np.float64(py) + 0.5, np.float64(xw[0]), np.float64(xw[1]),
                              np.float64(xw[2]), hf - np.float64(yw[0]), hf - np.float64(yw[1]), hf - np.float64(yw[2]))


@njit(cache=True, inline="always", error_model="numpy")
def _snapped_weights(px, py, xw, yw, width, height, subpixel_bits, k, bary, owner, r):
    """The screen weights of every snapping the implementation under test may reach, into
    rows ``r, r + 1, ...`` of ``bary`` (3, R) float64, each with ``owner`` ``k``; returns the
    next free row. Combination ``sub`` takes the second choice of the coordinates whose bits
    are set (x0 x1 x2 y0 y1 y2), in increasing order of ``sub`` as the reference visits them;
    a snapping that collapses the triangle draws nothing: no row (no candidate colour)."""
    fx, fy = np.float64(px) + 0.5, np.float64(py) + 0.5
    hf = np.float64(height)
    grid = np.float64(1 << subpixel_bits)
    half_w, half_h = width / 2, height / 2
    fx0, sx0, bx0 = snap_choices(xw[0], half_w, grid)
    fx1, sx1, bx1 = snap_choices(xw[1], half_w, grid)
    fx2, sx2, bx2 = snap_choices(xw[2], half_w, grid)
    fy0, sy0, by0 = snap_choices(yw[0], half_h, grid)
    fy1, sy1, by1 = snap_choices(yw[1], half_h, grid)
    fy2, sy2, by2 = snap_choices(yw[2], half_h, grid)
    fy0, sy0, fy1, sy1, fy2, sy2 = hf - fy0, hf - sy0, hf - fy1, hf - sy1, hf - fy2, hf - sy2  # image orientation
    mask = np.int64(bx0) | np.int64(bx1) << 1 | np.int64(bx2) << 2 | np.int64(by0) << 3 | np.int64(by1) << 4 \
        | np.int64(by2) << 5
    for sub in range(64):
        if sub & ~mask:
            continue
        b0, b1, b2 = point_barycentrics(
            fx, fy, sx0 if sub & 1 else fx0, sx1 if sub & 2 else fx1, sx2 if sub & 4 else fx2,
            sy0 if sub & 8 else fy0, sy1 if sub & 16 else fy1, sy2 if sub & 32 else fy2)
        if np.isfinite(b0) and np.isfinite(b1) and np.isfinite(b2):
            bary[0, r], bary[1, r], bary[2, r] = b0, b1, b2
            owner[r] = k
            r += 1
    return r


@njit(cache=True, nogil=True, error_model="numpy", pipeline_class=NoArrayCopies)
def colour_range_kernel(lo_item, hi_item, cand, ftri, pix, edge, tri, a, b, reach, area2, x_win, y_win, inv_w,
                        varyings, width, height, subpixel_bits, lit, light, knee, lo, hi):
    """The colours of candidates ``lo_item .. hi_item - 1`` of one draw whose exact codes are
    ``tolerance._code_range``'s ``umin`` and ``umax`` rows (``output.exact_codes`` of them
    gives those bit for bit), straight from the draw's arrays (no gathers; the call releases
    the GIL, for threads). Blocks of :data:`_BLOCK` candidates: the weights of each (the
    fixed ones and its snappings, in the reference's order), then every weight of the block
    shaded in one loop, then each candidate's colours kept in that order. (One shading and
    one keeping in the compiled code: each is inlined once, which keeps the compile short.)

    cand (C,) int64 -- candidate ``i`` is fragment ``cand[i]``; ftri (F,) int64, pix (F,)
    int64 (flat pixel, row 0 at the top), edge (F, 3) int64 -- each fragment's triangle,
    pixel and edge values; tri (T, 3) int64 -- each set-up triangle's corners (oriented
    order), indices into the per-vertex x_win, y_win (unsnapped, GL orientation), inv_w
    (L,) float32 and varyings (v2fColor, v2fNormal; (L, 6) float32); a, b (T, 3) int64
    (``setup.edge_coefficients``), reach (T,) float64 (the interpolation reach, fixed point),
    area2 (T,) int64 (> 0) per triangle; lit : bool (``default.frag``, else the normals
    shader); light (3, 3) float32 (:func:`light_rows`); knee (2, K) float32
    (:func:`knee_keys` of the scene's ``srgb``); lo, hi (C, 3) float32, out (row ``i``).
    """
    light_dir, diffuse, ambient = _row3(light, 0), _row3(light, 1), _row3(light, 2)
    bary = np.empty((3, _BLOCK * _ROWS))
    owner = np.empty(_BLOCK * _ROWS, np.int64)  # the candidate of the block each row of weights is of
    colour = np.empty((3, _BLOCK * _ROWS), np.float32)
    row_end = np.empty(_BLOCK, np.int64)
    iw_block = np.empty((3, _BLOCK), np.float32)
    var_block = np.empty((18, _BLOCK), np.float32)  # row 6 c + q: corner c's varying q
    for start in range(lo_item, hi_item, _BLOCK):
        n = min(_BLOCK, hi_item - start)
        r = 0
        for k in range(n):  # gather the block's corners, and each candidate's weights
            f = cand[start + k]
            t = ftri[f]
            for c in range(3):
                v = tri[t, c]
                iw_block[c, k] = inv_w[v]
                for q in range(6):
                    var_block[6 * c + q, k] = varyings[v, q]
            px, py = pix[f] % width, pix[f] // width
            xw, yw = _corner3(x_win, tri, t), _corner3(y_win, tri, t)
            for j in range(_FIXED):
                bary[0, r], bary[1, r], bary[2, r] = _fixed_weights(j, px, py, _row3(edge, f), _row3(a, t),
                                                                    _row3(b, t), reach[t], area2[t], xw, yw, height)
                owner[r] = k
                r += 1
            r = row_end[k] = _snapped_weights(px, py, xw, yw, width, height, subpixel_bits, k, bary, owner, r)
        for i in range(r):  # shade every row of weights (a loop the compiler vectorises)
            k = owner[i]
            colour[0, i], colour[1, i], colour[2, i] = shade_candidate(
                bary[0, i], bary[1, i], bary[2, i], (iw_block[0, k], iw_block[1, k], iw_block[2, k]),
                (var_block[0, k], var_block[1, k], var_block[2, k], var_block[3, k], var_block[4, k], var_block[5, k]),
                (var_block[6, k], var_block[7, k], var_block[8, k], var_block[9, k], var_block[10, k],
                 var_block[11, k]),
                (var_block[12, k], var_block[13, k], var_block[14, k], var_block[15, k], var_block[16, k],
                 var_block[17, k]),
                lit, light_dir, diffuse, ambient)
        first = 0
        for k in range(n):  # keep each candidate's colours, in the reference's order
            held = _EMPTY
            for i in range(first, row_end[k]):
                held = _keep3(colour[0, i], colour[1, i], colour[2, i], knee, held)
            first = row_end[k]
            lo[start + k, 0], lo[start + k, 1], lo[start + k, 2] = held[1], held[5], held[9]
            hi[start + k, 0], hi[start + k, 1], hi[start + k, 2] = held[3], held[7], held[11]


@njit(cache=True, inline="always")
def _row3(v, i):
    """Row ``i`` of an ``(N, 3)`` array as a tuple."""
    return v[i, 0], v[i, 1], v[i, 2]


@njit(cache=True, inline="always")
def _corner3(per_vertex, tri, t):
    """``per_vertex`` at triangle ``t``'s three corners, a tuple."""
    return per_vertex[tri[t, 0]], per_vertex[tri[t, 1]], per_vertex[tri[t, 2]]


def light_rows(scene) -> np.ndarray:
    """``(3, 3) float32``: the scene light's direction, diffuse and ambient colours."""
    light = scene.light
    return np.stack([light.direction, light.diffuse, light.ambient]).astype(F32)


def draw_code_range(scene, draw, cand, ftri, pix, edge, tri, a, b, reach, area2, x_win, y_win, inv_w, varyings,
                    subpixel_bits: int, n_threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """``tolerance._code_range`` of candidates ``cand`` ((C,) int64 fragment rows) of one
    draw, from the draw's arrays as :func:`colour_range_kernel` takes them (no gathers), on up
    to ``n_threads`` threads: ``(umin, umax)``, each ``(C, 3) float64``, bit for bit."""
    if not draw.seed_shader:
        raise ValueError("numba_bounds_shade shades the seed's fragment shaders only (Draw.seed_shader)")
    from .numba_backend import _in_threads

    lo = np.empty((cand.size, 3), F32)
    hi = np.empty((cand.size, 3), F32)
    # (about half a microsecond a candidate: ranges of a few thousand are worth a thread)
    _in_threads(min(n_threads, cand.size // 4096 + 1), cand.size, colour_range_kernel, cand, ftri, pix, edge, tri, a,
                b, reach, area2, x_win, y_win, inv_w, varyings, scene.width, scene.height, subpixel_bits,
                draw.shading == "lit", light_rows(scene), knee_keys(bool(scene.srgb)), lo, hi)
    return output.exact_codes(lo, scene.srgb), output.exact_codes(hi, scene.srgb)


def code_range(scene, batch, cand: np.ndarray, subpixel_bits: int, n_threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Twin of :func:`softraster.tolerance._code_range` (same arguments; ``batch`` a
    ``tolerance._Batch``): unrounded codes ``(umin, umax)``, each ``(C, 3) float64``, bit for bit."""
    from .numba_tolerance import _Corners

    frags = batch.frags
    rows = np.flatnonzero(cand)
    tri = frags.tri[rows]
    # the batch's jitter is per fragment: give each candidate a triangle row of its own, and
    # the corners' attributes of the vertices it uses only
    used, local = np.unique(batch.tris.tri[tri], return_inverse=True)
    corners = _Corners(batch.geom, used)
    a, b, reach = (v[rows] for v in batch.jitter)
    every = np.arange(rows.size, dtype=np.int64)
    return draw_code_range(scene, batch.draw, every, every, frags.pix[rows], frags.edge[rows], local.reshape(-1, 3), a,
                           b, reach, batch.tris.area2[tri], corners.win.x_win, corners.win.y_win, corners.win.inv_w,
                           corners.varyings, subpixel_bits, n_threads)

# each kernel's disk cache follows the helpers and constants it is compiled from, in any module
key_on_dependencies(globals())
