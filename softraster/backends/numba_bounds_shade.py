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
machine). So no compiled code gives those codes bit for bit; but the exact code is a strictly
increasing function of the float32 colour, except across the sRGB formula's branch point,
where it steps *down* by 6.5e-6 codes. The kernels therefore compare colours by
:func:`code_key` (which orders like ``exact_codes`` on every float32), keep the colour, and
the least code is ``exact_codes`` of the colour kept: the same bits as the reference's
running ``np.minimum``.

Ties: ``np.minimum(held, new)`` and ``np.maximum`` return ``new`` when the two are equal
(visible only as the sign of a zero: the normals shader gives ``-0.0``); the kernels keep the
newer colour on equal keys and visit the barycentrics in the reference's order.

Only the seed's shaders (``Draw.seed_shader``): callers fall back to the reference for the
others, as the Numba renderer does.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..pipeline import output
from ..tolerance import VIEWPORT_ROUNDING
from .numba_kernels import _normalize3, clamp01, np_maximum

#: The sRGB formula's branch point (``output.linear_to_srgb``).
_SRGB_KNEE = 0.0031308
#: How far :func:`code_key` may lie from ``output.exact_codes`` (codes): libm's and a vector
#: library's ``pow`` differ by an ulp or so (5.7e-14 codes, measured over every float32); an
#: in-kernel decision on codes (``umax - umin > 0.5``, ``ceil(lo - 1.0625)``) made from keys is
#: certain when the keys clear its edge by this much per key, else recompute it with NumPy.
CODE_KEY_SLACK = 1e-9
#: jittered samples, in the reference's order (``_code_range``)
_JITTER = ((0, 0), (1, 1), (1, -1), (-1, 1), (-1, -1))


@njit(cache=True, inline="always")
def code_key(c, srgb):
    """``float64`` key of a clamped float32 colour ``c`` that orders as ``output.exact_codes``
    does (and equals it without sRGB, and below the sRGB branch point). Above it, it is
    libm's ``255 (1.055 c^(1/2.4) - 0.055)``: within :data:`CODE_KEY_SLACK` of NumPy's."""
    x = np.float64(c)
    if not srgb:
        return 255.0 * x
    if x < _SRGB_KNEE:
        return 255.0 * (12.92 * x)
    return 255.0 * (1.055 * x ** (1 / 2.4) - 0.055)


@njit(cache=True, inline="always")
def _keep(c, srgb, k_lo, c_lo, k_hi, c_hi):
    """One channel of ``widen``'s ``np.minimum`` / ``np.maximum`` (the newer wins a tie)."""
    k = code_key(c, srgb)
    if k <= k_lo:
        k_lo, c_lo = k, c
    if k >= k_hi:
        k_hi, c_hi = k, c
    return k_lo, c_lo, k_hi, c_hi


@njit(cache=True, inline="always", error_model="numpy")
def shade_candidate(b0, b1, b2, iw, v0, v1, v2, lit, light_dir, diffuse, ambient):
    """Clamped colour ``(r, g, b)`` float32 of one fragment with screen weights ``b0, b1, b2``
    (float64): twin of ``widen``'s ``np.nan_to_num``, ``shade.perspective_weights``,
    ``shade.interpolate``, the seed's fragment shaders (``shade.shade_lit`` /
    ``shade.shade_normals``, ``render.fragment_shader``) and ``output.clamp01``.

    ``iw`` UniTuple(float32, 3): the corners' ``1/w``; ``v0, v1, v2`` UniTuple(float32, 6):
    their v2fColor and v2fNormal. (``nan_to_num`` turns inf into the largest float64, which
    the float32 cast turns back into inf: only NaN needs handling.)
    """
    if b0 != b0:
        b0 = 0.0
    if b1 != b1:
        b1 = 0.0
    if b2 != b2:
        b2 = 0.0
    q0 = np.float32(b0) * iw[0]
    q1 = np.float32(b1) * iw[1]
    q2 = np.float32(b2) * iw[2]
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


@njit(cache=True, inline="always", error_model="numpy")
def candidate_colour_range(px, py, edge, a, b, reach, area2, xw, yw, iw, v0, v1, v2, width, height, subpixel_bits,
                           lit, light_dir, diffuse, ambient, srgb):
    """The colours of one candidate fragment whose exact codes are ``tolerance._code_range``'s
    ``umin`` and ``umax`` rows: ``(lo_r, lo_g, lo_b, hi_r, hi_g, hi_b)`` float32
    (``output.exact_codes`` of them gives those rows bit for bit).

    px, py : int -- the pixel (column, row; row 0 at the top)
    edge, a, b : UniTuple(int64, 3) -- the fragment's edge values and its triangle's edge
        coefficients (``setup.edge_coefficients``)
    reach : float64 -- the interpolation reach (``_Batch.jitter``'s third), fixed point
    area2 : int64 -- the set-up triangle's doubled area (> 0)
    xw, yw, iw : UniTuple(float32, 3) -- the corners' unsnapped window x, y (GL orientation)
        and ``1/w``, in the set-up (oriented) corner order
    v0, v1, v2 : UniTuple(float32, 6) -- the corners' v2fColor and v2fNormal
    width, height, subpixel_bits : int; lit : bool (``default.frag``, else the normals shader);
    light_dir, diffuse, ambient : (3,) float32; srgb : bool
    """
    inf = np.inf
    kl0 = kl1 = kl2 = inf
    kh0 = kh1 = kh2 = -inf
    cl0 = cl1 = cl2 = ch0 = ch1 = ch2 = np.float32(0.0)
    # the reference's triangle, the sample jittered
    area = np.float64(area2)
    for j in range(5):
        sx, sy = _JITTER[j]
        bary0 = (np.float64(edge[0]) + np.float64(a[0] * sx + b[0] * sy) * reach) / area
        bary1 = (np.float64(edge[1]) + np.float64(a[1] * sx + b[1] * sy) * reach) / area
        bary2 = (np.float64(edge[2]) + np.float64(a[2] * sx + b[2] * sy) * reach) / area
        r, g, bl = shade_candidate(bary0, bary1, bary2, iw, v0, v1, v2, lit, light_dir, diffuse, ambient)
        kl0, cl0, kh0, ch0 = _keep(r, srgb, kl0, cl0, kh0, ch0)
        kl1, cl1, kh1, ch1 = _keep(g, srgb, kl1, cl1, kh1, ch1)
        kl2, cl2, kh2, ch2 = _keep(bl, srgb, kl2, cl2, kh2, ch2)
    # float corners (the centre in pixels, image orientation); non-finite weights are shaded
    fx, fy = np.float64(px) + 0.5, np.float64(py) + 0.5
    hf = np.float64(height)
    bary0, bary1, bary2 = point_barycentrics(fx, fy, np.float64(xw[0]), np.float64(xw[1]), np.float64(xw[2]),
                                             hf - np.float64(yw[0]), hf - np.float64(yw[1]), hf - np.float64(yw[2]))
    r, g, bl = shade_candidate(bary0, bary1, bary2, iw, v0, v1, v2, lit, light_dir, diffuse, ambient)
    kl0, cl0, kh0, ch0 = _keep(r, srgb, kl0, cl0, kh0, ch0)
    kl1, cl1, kh1, ch1 = _keep(g, srgb, kl1, cl1, kh1, ch1)
    kl2, cl2, kh2, ch2 = _keep(bl, srgb, kl2, cl2, kh2, ch2)
    # every snapping the implementation under test may reach: combination ``sub`` takes the
    # second choice of the coordinates whose bits are set (x0 x1 x2 y0 y1 y2), in increasing
    # order of ``sub`` as the reference visits them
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
        bary0, bary1, bary2 = point_barycentrics(
            fx, fy, sx0 if sub & 1 else fx0, sx1 if sub & 2 else fx1, sx2 if sub & 4 else fx2,
            sy0 if sub & 8 else fy0, sy1 if sub & 16 else fy1, sy2 if sub & 32 else fy2)
        # a snapping that collapses the triangle draws nothing: no candidate colour
        if not (np.isfinite(bary0) and np.isfinite(bary1) and np.isfinite(bary2)):
            continue
        r, g, bl = shade_candidate(bary0, bary1, bary2, iw, v0, v1, v2, lit, light_dir, diffuse, ambient)
        kl0, cl0, kh0, ch0 = _keep(r, srgb, kl0, cl0, kh0, ch0)
        kl1, cl1, kh1, ch1 = _keep(g, srgb, kl1, cl1, kh1, ch1)
        kl2, cl2, kh2, ch2 = _keep(bl, srgb, kl2, cl2, kh2, ch2)
    return cl0, cl1, cl2, ch0, ch1, ch2


@njit(cache=True, nogil=True, error_model="numpy")
def colour_range_kernel(pix, width, height, edge, a, b, reach, area2, x_win, y_win, inv_w, varyings, subpixel_bits, lit,
                        light_dir, diffuse, ambient, srgb, lo, hi):
    """:func:`candidate_colour_range` for ``C`` candidates of one draw.

    pix (C,) int64 flat pixel; edge, a, b (C, 3) int64; reach (C,) float64; area2 (C,) int64;
    x_win, y_win, inv_w (C, 3) float32 and varyings (C, 3, 6) float32 at the candidates'
    corners (set-up order); lo, hi (C, 3) float32, out.
    """
    for f in range(pix.shape[0]):
        xw = (x_win[f, 0], x_win[f, 1], x_win[f, 2])
        yw = (y_win[f, 0], y_win[f, 1], y_win[f, 2])
        iw = (inv_w[f, 0], inv_w[f, 1], inv_w[f, 2])
        v = varyings[f]
        v0 = (v[0, 0], v[0, 1], v[0, 2], v[0, 3], v[0, 4], v[0, 5])
        v1 = (v[1, 0], v[1, 1], v[1, 2], v[1, 3], v[1, 4], v[1, 5])
        v2 = (v[2, 0], v[2, 1], v[2, 2], v[2, 3], v[2, 4], v[2, 5])
        out = candidate_colour_range(
            pix[f] % width, pix[f] // width, (edge[f, 0], edge[f, 1], edge[f, 2]), (a[f, 0], a[f, 1], a[f, 2]),
            (b[f, 0], b[f, 1], b[f, 2]), reach[f], area2[f], xw, yw, iw, v0, v1, v2, width, height, subpixel_bits, lit,
            light_dir, diffuse, ambient, srgb)
        lo[f, 0], lo[f, 1], lo[f, 2] = out[0], out[1], out[2]
        hi[f, 0], hi[f, 1], hi[f, 2] = out[3], out[4], out[5]


def colour_range(scene, batch, cand: np.ndarray, subpixel_bits: int) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``, each ``(C, 3) float32``: the clamped colours of the candidates
    (``cand``, (F,) bool over ``batch``'s fragments) whose exact codes are the least and the
    greatest (see :func:`candidate_colour_range`)."""
    draw = batch.draw
    if not draw.seed_shader:
        raise ValueError("numba_bounds_shade shades the seed's fragment shaders only (Draw.seed_shader)")
    geom, tris = batch.geom, batch.tris
    t = batch.frags.tri[cand]
    corners = tris.tri[t]
    a, b, reach = (v[cand] for v in batch.jitter)
    lo = np.empty((t.size, 3), np.float32)
    hi = np.empty((t.size, 3), np.float32)
    light = scene.light
    colour_range_kernel(batch.frags.pix[cand], scene.width, scene.height, batch.frags.edge[cand], a, b, reach,
                        tris.area2[t], geom.win.x_win[corners], geom.win.y_win[corners], geom.win.inv_w[corners],
                        geom.varyings_at(corners), subpixel_bits, draw.shading == "lit", light.direction,
                        light.diffuse, light.ambient, scene.srgb, lo, hi)
    return lo, hi


def code_range(scene, batch, cand: np.ndarray, subpixel_bits: int) -> tuple[np.ndarray, np.ndarray]:
    """Twin of :func:`softraster.tolerance._code_range` (same arguments): unrounded codes
    ``(umin, umax)``, each ``(C, 3) float64``, bit for bit."""
    lo, hi = colour_range(scene, batch, cand, subpixel_bits)
    return output.exact_codes(lo, scene.srgb), output.exact_codes(hi, scene.srgb)
