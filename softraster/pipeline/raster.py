"""Stage 4: coverage and depth, for all triangles of a draw at once.

Point sampling at pixel centres ``(i + 1/2, j + 1/2)``, exact int64 edge functions on the
snapped corners, and llvmpipe's tie rule for centres exactly on an edge (see
:func:`~softraster.pipeline.setup.edge_coefficients`), so that triangles
sharing an edge cover each centre exactly once. Depth is screen-linear,
``z = b0 z0 + b1 z1 + b2 z2``, computed in float64 (more than a GPU uses, so that the
reference sits in the middle of what correct float32 hardware may produce) and quantised to
the 24-bit depth buffer's steps.

Candidates are generated per (triangle, pixel row) span of each bounding box, narrowed to
the columns between the triangle's edges on wide boxes, and processed in chunks of about
:data:`CHUNK_PIXELS` candidate pixels: memory stays bounded whatever the triangles' sizes,
and no Python loop runs per triangle or per pixel.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np

from .setup import HALF, ONE, Triangles, edge_coefficients

#: Candidate pixels per chunk: small enough that a chunk's arrays (about 1 MB each) stay in
#: the processor's caches and in memory the allocator has at hand (a chunk of a million
#: candidates made a figure-3 frame a third slower, in cache misses and freshly mapped pages),
#: large enough that NumPy's per-call cost stays small.
CHUNK_PIXELS = 1 << 15
#: Rows of boxes wider than this many pixels are narrowed to the centres the edges admit
#: (:func:`_row_columns`) before the centres are tested.
NARROW_WIDTH = 4
DEPTH_BITS = 24
DEPTH_MAX = (1 << DEPTH_BITS) - 1


@dataclass
class Fragments:
    """Covered pixel centres of some triangles.

    tri : (F,) int64 -- row in the draw's :class:`~softraster.pipeline.setup.Triangles`
    pix : (F,) int64 -- flat pixel index ``y * W + x`` (image orientation)
    edge : (F, 3) int64 -- edge functions ``E_i``: barycentric weight ``b_i = E_i / area2``
        (a transposed view of edge-major ``(3, F)`` rows)
    """

    tri: np.ndarray
    pix: np.ndarray
    edge: np.ndarray


def _ranges(lengths: np.ndarray):
    """For ``(N,) int64`` lengths: (owner, offset) of every element of the concatenated ranges."""
    owner = np.repeat(np.arange(lengths.size), lengths)
    starts = np.cumsum(lengths) - lengths
    return owner, np.arange(owner.size) - starts[owner]


def _chunks(sizes: np.ndarray, budget: int) -> Iterator[tuple[int, int]]:
    """Consecutive ``[lo, hi)`` runs of items whose sizes sum to about ``budget``."""
    if sizes.size == 0:
        return
    group = np.cumsum(sizes) // budget
    cuts = np.flatnonzero(np.diff(group)) + 1
    bounds = np.concatenate([[0], cuts, [sizes.size]])
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        yield int(lo), int(hi)


def rasterize(t: Triangles, width: int, chunk_pixels: int = CHUNK_PIXELS, slack=None, *, tie_x: str = "left",
              tie_y: str = "bottom") -> Iterator[Fragments]:
    """Yield the covered pixel centres of all triangles ``t``, chunk by chunk.

    ``slack`` ((T, 3) int64, optional) widens each edge: a centre counts as covered when
    ``E_i + slack_i`` passes the test. The tolerance model uses it to find the centres a
    slightly different snapping could cover; rendering never does. ``tie_x``, ``tie_y``:
    the tie rule (:func:`~softraster.pipeline.setup.edge_coefficients`).
    """
    # Every array from here on is edge-major, (3, N) int64: row i is edge i, so that each
    # operation runs along a long contiguous row (NumPy loops over (N, 3) rows 3 at a time).
    a, b, c, owns_ties = (e.T for e in edge_coefficients(t, tie_x, tie_y))
    bias = owns_ties.astype(np.int64) - 1  # covered iff E + bias >= 0: E > 0, or E == 0 on an owning edge
    if slack is not None:
        bias = bias + slack.T
    x0, x1, y0, y1 = t.bbox.T
    span_w, span_h = x1 - x0 + 1, y1 - y0 + 1
    for lo, hi in _chunks(span_w * span_h, chunk_pixels):
        span_tri, row = _ranges(span_h[lo:hi])
        span_tri += lo
        span_y = y0[span_tri] + row
        span_x0, span_x1 = x0[span_tri], x1[span_tri]
        # the span's edges, (3, S) int64
        span_a, span_b, span_c, span_bias = (np.take(e, span_tri, axis=1) for e in (a, b, c, bias))
        wide = np.flatnonzero(span_w[span_tri] > NARROW_WIDTH)  # (narrowing a narrow row costs more than it saves)
        if wide.size:
            span_x0[wide], span_x1[wide] = _row_columns(*(np.take(e, wide, axis=1) for e in (span_a, span_b, span_c, span_bias)),
                                                        span_x0[wide], span_x1[wide], span_y[wide])
        widths = np.maximum(span_x1 - span_x0 + 1, 0)
        # E + bias at the span's first centre; each column further right adds a * ONE (exact in integers)
        span_test = span_a * (span_x0 * ONE + HALF) + span_b * (span_y * ONE + HALF) + span_c + span_bias
        for s_lo, s_hi in _chunks(widths, chunk_pixels):
            owner, col = _ranges(widths[s_lo:s_hi])
            owner += s_lo
            test = np.take(span_test, owner, axis=1) + np.take(span_a, owner, axis=1) * (col * ONE)
            covered = np.flatnonzero((test[0] >= 0) & (test[1] >= 0) & (test[2] >= 0))
            owner = owner[covered]
            edge = np.take(test, covered, axis=1) - np.take(span_bias, owner, axis=1)
            yield Fragments(span_tri[owner], np.take(span_y * width + span_x0, owner) + col[covered], edge.T)


def _row_columns(a, b, c, bias, x0, x1, y):
    """The first and last column of row ``y`` (per span, ``(S,) int64``) whose pixel centre
    every edge admits, within ``x0 .. x1``: the test ``E + bias >= 0`` solved for the column
    in integers, so that only those centres are tested (a thin triangle's box holds many
    more). ``a, b, c, bias``: ``(3, S) int64``, the span's triangle's edges, edge-major."""
    # a (px ONE + HALF) + b cy + c + bias >= 0  <=>  (a ONE) px >= need
    need = -(b * (y * ONE + HALF) + c + bias + a * HALF)
    q = a * ONE
    safe_q = np.where(q == 0, 1, q)
    first = np.where(q > 0, -(-need // safe_q), np.where((q == 0) & (need > 0), x1 + 1, x0))
    last = np.where(q < 0, need // safe_q, x1)  # (dividing by q < 0 turns >= into <=)
    return np.maximum(first.max(axis=0), x0), np.minimum(last.min(axis=0), x1)


def barycentrics(frags: Fragments, t: Triangles) -> np.ndarray:
    """``(F, 3) float64`` screen-space barycentric weights at the fragments' centres."""
    return frags.edge / t.area2[frags.tri, None].astype(np.float64)


def barycentrics_at(frags: Fragments, width: int, x_corner: np.ndarray, y_corner: np.ndarray) -> np.ndarray:
    """``(F, 3) float64`` screen-space weights of the fragments' centres in triangles with
    corners ``(F, 3)`` (any float, pixels, image orientation): attribute planes set up on
    other corners than the snapped ones (unsnapped float corners, as llvmpipe does)."""
    px, py = frags.pix % width + 0.5, frags.pix // width + 0.5
    return point_barycentrics(px, py, x_corner, y_corner)


def point_barycentrics(px: np.ndarray, py: np.ndarray, cx: np.ndarray, cy: np.ndarray) -> np.ndarray:
    """``(F, 3) float64`` barycentrics of points ``(F,)`` in triangles with corners ``(F, 3)``."""
    x0, x1, x2 = (cx[:, i].astype(np.float64) for i in range(3))
    y0, y1, y2 = (cy[:, i].astype(np.float64) for i in range(3))
    with np.errstate(invalid="ignore", divide="ignore"):
        area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
        b1 = ((px - x0) * (y2 - y0) - (py - y0) * (x2 - x0)) / area
        b2 = ((x1 - x0) * (py - y0) - (y1 - y0) * (px - x0)) / area
        # a zero-area triangle gives inf and NaN here, and inf - inf below: the NaNs are wanted
        return np.stack([1.0 - b1 - b2, b1, b2], axis=1)


#: depth buffer formats: 24-bit unsigned normalised (the reference) or 32-bit float
DEPTH_FORMATS = ("unorm24", "float32")


def depth24(bary: np.ndarray, z_corner: np.ndarray, depth_format: str = "unorm24", clip_depth: bool = False) -> np.ndarray:
    """Screen-linear window depth, quantised: ``(F, 3) float64`` weights, ``(F, 3) float32``
    corner depths -> ``(F,) int64`` in ``0 .. 2**24 - 1``.

    ``depth_format="float32"`` gives the float32 depth's bit pattern instead (it orders like
    the value for depths in ``[0, 1]``). ``clip_depth``: depths outside ``[0, 1]`` give -1
    (a rasterizer without near/far clipping discards such fragments; :func:`depth.fragment_keys`).
    """
    z = bary[:, 0] * z_corner[:, 0] + bary[:, 1] * z_corner[:, 1] + bary[:, 2] * z_corner[:, 2]
    if depth_format == "unorm24":
        d = np.rint(np.clip(z, 0.0, 1.0) * DEPTH_MAX).astype(np.int64)
    elif depth_format == "float32":
        d = np.clip(z, 0.0, 1.0).astype(np.float32).view(np.int32).astype(np.int64)
    else:
        raise ValueError(f"depth_format must be one of {DEPTH_FORMATS}, got {depth_format!r}")
    if clip_depth:
        d[~((z >= 0.0) & (z <= 1.0))] = -1
    return d
