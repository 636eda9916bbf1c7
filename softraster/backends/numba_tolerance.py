"""The Numba backend's bounds: :func:`softraster.tolerance.compute_tolerance`, compiled.

``tolerance(scene, subpixel_bits)`` gives the same :class:`~softraster.tolerance.Tolerance`
as the NumPy definition, bit for bit (``lower``, ``upper``, ``reason``), with the tolerant
rasterization and both passes in the kernels of
:mod:`softraster.backends.numba_tolerance_kernels`. Per draw (a draw wholly outside the
frustum is skipped, as the renderer does: it has no triangle there):

1. ``draw_geometry``: the reference's own vertex stage, clipping and snapping (NumPy);
2. :func:`~softraster.backends.numba_tolerance_kernels.uncertain_triangles`: margins,
   facing, culling and the widened boxes; a triangle whose box holds no pixel centre (most
   of the roll's 0.02-pixel triangles) is dropped after its corner loads;
3. :func:`~softraster.backends.numba_tolerance_kernels.tolerant_fragments`: the slack, the
   fragments, ``sure`` and ``blocks``, the window depth; pass 1 runs on them at once, and
   they are kept, with the corners' attributes, for pass 2 (no geometry is redone).

Pass 2 selects the candidates of every draw against the final blockers, and shades them
(``_code_range``: every attribute set-up the bounds allow; compiled by
:mod:`~softraster.backends.numba_bounds_shade`) into the per-pixel spans; the
clear colour and the final rounding are the definition's own code (``tolerance._finish``).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from .. import tolerance as T
from ..pipeline import output, raster, setup
from ..pipeline.render import draw_bounds, draw_geometry, draw_offsets, draw_outside_frustum
from ..scene import Scene
from . import numba_backend, numba_bounds_shade
from . import numba_tolerance_kernels as K


@dataclass
class _DrawFragments:
    """One draw's tolerant fragments, kept from pass 1 for pass 2.

    draw : the scene's draw
    corners : the attributes of the vertices its triangles use, compacted (``win``:
        ``inv_w``, ``x_win``, ``y_win`` (L,) float32; ``varyings`` (L, 6) float32)
    tris : :class:`~softraster.pipeline.setup.Triangles` (``tri`` indexes ``corners``)
    a, b : (T, 3) int64 edge coefficients; reach : (T,) float64; z_slack : (T,) float64
    ftri, pix : (F,) int64; edge : (F, 3) int64; sure, blocks : (F,) bool (``blocks``: pass 1
        only); z : (F,) float64
    """

    draw: object
    corners: object
    tris: setup.Triangles
    a: np.ndarray
    b: np.ndarray
    reach: np.ndarray
    z_slack: np.ndarray
    ftri: np.ndarray
    pix: np.ndarray
    edge: np.ndarray
    sure: np.ndarray
    blocks: np.ndarray | None
    z: np.ndarray


#: candidates per work item of pass 2's shading (the threads take items in turn)
CANDIDATE_CHUNK = 1 << 13


class _Corners:
    """The few vertices a draw's kept triangles use, in the shape ``tolerance._code_range``
    reads a draw's geometry: ``win.inv_w``, ``win.x_win``, ``win.y_win``, ``varyings_at``."""

    def __init__(self, geom, used: np.ndarray):
        win = geom.win
        self.win = SimpleNamespace(inv_w=win.inv_w[used], x_win=win.x_win[used], y_win=win.y_win[used])
        self.varyings = geom.varyings_at(used)  # (a pure function of each vertex)

    def varyings_at(self, idx: np.ndarray) -> np.ndarray:
        return self.varyings[idx]


def tolerance(scene: Scene, subpixel_bits: int = 8) -> T.Tolerance:
    """Per-pixel admissible colour bounds of ``scene``, bit for bit those of
    :func:`softraster.tolerance.compute_tolerance` (whole frame).

    Draws are worked on by the backend's threads (:func:`~.numba_backend.thread_count`; one
    for a small frame), a range of draws each: their fragments, then their candidates' codes;
    the per-pixel reductions run on the calling thread, draw after draw, in order.
    """
    margin_px = T._margin_px(subpixel_bits)  # validates
    numba_backend._say_if_compiling(K.KERNELS + (numba_bounds_shade.colour_range_kernel,))
    w, h = scene.width, scene.height
    n = w * h
    depth_test = bool(scene.depth_test)
    paired, blocker, farthest = T._pass1_buffers(n, depth_test)
    none_z, none_s = np.zeros(0, np.float64), np.zeros(0, np.int64)
    blocker_z, farthest_z = (blocker, farthest) if depth_test else (none_z, none_z)
    blocker_s, farthest_s = (none_s, none_s) if depth_test else (blocker, farthest)
    offsets = draw_offsets(scene)
    todo = [(draw, int(offsets[d])) for d, (draw, box) in enumerate(zip(scene.draws, draw_bounds(scene)))
            if not draw_outside_frustum(scene, draw, box)]
    work = n // 4 + sum(draw.mesh.vertex_count + draw.mesh.triangle_count for draw, _ in todo)
    n_threads = 1 if work < numba_backend.SMALL_WORK else numba_backend.thread_count()

    kept = [None] * len(todo)

    def fragments(lo_draw, hi_draw):
        for k in range(lo_draw, hi_draw):
            kept[k] = _draw_fragments(scene, *todo[k], margin_px)

    numba_backend._in_threads(n_threads, len(todo), fragments)
    kept = [fr for fr in kept if fr is not None]
    for fr in kept:
        K.pass1_blockers(fr.ftri, fr.pix, fr.sure, fr.blocks, fr.z, fr.z_slack, fr.tris.seq, depth_test, paired,
                         blocker_z, farthest_z, blocker_s, farthest_s)
        fr.blocks = None  # (pass 2 does not read it)
    K.resolve_pairs(paired, depth_test, blocker_z, farthest_z, blocker_s, farthest_s)

    # pass 2, on work items of about CANDIDATE_CHUNK candidates (a draw's, or part of them)
    chosen = [K.candidates(fr.ftri, fr.pix, fr.z, fr.z_slack, fr.tris.seq, depth_test, blocker_z, blocker_s)
              for fr in kept]
    items = [(fr, cand[k:k + CANDIDATE_CHUNK]) for fr, cand in zip(kept, chosen)
             for k in range(0, cand.size, CANDIDATE_CHUNK)]
    shaded = [None] * len(items)

    def shade(lo_item, hi_item):
        for i in range(lo_item, hi_item):
            fr, cand = items[i]
            shaded[i] = (fr.pix[cand], fr.sure[cand], *_code_range(scene, fr, cand, subpixel_bits))

    numba_backend._in_threads(n_threads, len(items), shade)
    slot = np.full(n, -1, np.int32)  # the pixel's row in the spans, once a candidate reached it
    n_slots = np.zeros(1, np.int64)
    n_spans = min(n, sum(c.size for c in chosen))  # (a row per pixel the candidates reach, at most)
    span_lo, span_hi = np.empty((n_spans, 3)), np.empty((n_spans, 3))
    reason, n_sure = np.zeros(n, np.uint8), np.zeros(n, np.int32)
    for item in shaded:
        K.pass2_accumulate(*item, np.uint8(T.INTERP), np.uint8(T.EDGE), slot, n_slots, span_lo, span_hi, reason,
                           n_sure)
    return _finish(scene, depth_test, blocker_z, blocker_s, slot, span_lo, span_hi, reason, n_sure, subpixel_bits,
                   n_threads)


def _finish(scene, depth_test, blocker_z, blocker_s, slot, span_lo, span_hi, reason, n_sure, subpixel_bits,
            n_threads) -> T.Tolerance:
    """``tolerance._finish``, compiled: the depth reason, the clear colour, the rounding."""
    h, w = scene.height, scene.width
    clear = output.exact_codes(output.clamp01(scene.clear_color)[None], scene.srgb)[0]
    lower, upper = np.empty((h * w, 3), np.uint8), np.empty((h * w, 3), np.uint8)
    numba_backend._in_threads(n_threads, h * w, K.finish_bounds, slot, span_lo, span_hi, reason, n_sure, depth_test,
                              blocker_z, blocker_s, clear, np.uint8(T.DEPTH), T.ROUNDING_CODES + T.ARITHMETIC_CODES,
                              lower, upper)
    return T.Tolerance(lower.reshape(h, w, 3), upper.reshape(h, w, 3), reason.reshape(h, w), subpixel_bits)


def _draw_fragments(scene: Scene, draw, first_seq: int, margin_px: float):
    """Twin of ``tolerance._fragments`` for one draw (the whole frame): its fragments, or
    None when none of its triangles' widened boxes holds a pixel centre."""
    geom = draw_geometry(scene, draw, first_seq)
    tri = np.ascontiguousarray(geom.tri, np.int64)
    n_tri = tri.shape[0]
    if n_tri == 0:
        return None
    win = geom.win
    src, area2, bbox = np.empty(n_tri, np.int64), np.empty(n_tri, np.int64), np.empty((n_tri, 4), np.int64)
    tri_out, x_out, y_out = (np.empty((n_tri, 3), np.int64) for _ in range(3))
    delta, flags, shared = np.empty(n_tri, np.float64), np.empty(n_tri, np.uint8), np.empty((n_tri, 3), np.bool_)
    valid = np.ascontiguousarray(np.broadcast_to(win.valid, win.x_fix.shape), np.bool_)
    n = K.uncertain_triangles(np.ascontiguousarray(win.x_fix, np.int64), np.ascontiguousarray(win.y_fix, np.int64),
                              valid, tri, np.ascontiguousarray(geom.clipped, np.bool_), scene.width, scene.height,
                              bool(scene.cull_back_faces), margin_px * setup.ONE,
                              (margin_px + T.CLIP_SLACK_PX) * setup.ONE, src, tri_out, x_out, y_out, area2, bbox,
                              delta, flags, shared)
    if n == 0:
        return None
    a, b = np.empty((n, 3), np.int64), np.empty((n, 3), np.int64)
    reach, z_slack = np.empty(n, np.float64), np.empty(n, np.float64)
    ftri, pix, edge, sure, blocks, z = K.tolerant_fragments(
        x_out, y_out, tri_out, area2, bbox, delta, flags, shared, np.ascontiguousarray(win.z_win, np.float32), n,
        scene.width, margin_px * setup.ONE, T.INTERP_REACH_STEPS, T.DEPTH_SLACK, a, b, reach, z_slack)
    if pix.size == 0:
        return None
    used, local = K.used_corners(tri_out, n, win.x_fix.shape[0])
    tris = setup.Triangles(local, geom.seq[src[:n]], x_out[:n], y_out[:n], area2[:n], bbox[:n])
    return _DrawFragments(draw, _Corners(geom, used), tris, a, b, reach, z_slack, ftri, pix, edge, sure, blocks, z)


def _code_range(scene: Scene, fr: _DrawFragments, cand: np.ndarray, subpixel_bits: int):
    """``tolerance._code_range`` of the candidate fragments ``cand`` ((C,) int64) of one
    draw: ``(umin, umax)``, each ``(C, 3) float64``; compiled
    (:func:`~.numba_bounds_shade.draw_code_range`, on the calling thread) for the seed's
    shaders, the definition's own code for the others (a mistaken program's, as
    ``softraster diagnose`` makes)."""
    if fr.draw.seed_shader:
        win = fr.corners.win
        return numba_bounds_shade.draw_code_range(scene, fr.draw, cand, fr.ftri, fr.pix, fr.edge, fr.tris.tri, fr.a,
                                                  fr.b, fr.reach, fr.tris.area2, win.x_win, win.y_win, win.inv_w,
                                                  fr.corners.varyings, subpixel_bits)
    t = fr.ftri[cand]
    batch = T._Batch(fr.draw, fr.corners, fr.tris, raster.Fragments(t, fr.pix[cand], fr.edge[cand]), None, None,
                     None, None, None, (fr.a[t], fr.b[t], fr.reach[t]))
    return T._code_range(scene, batch, np.ones(cand.size, bool), subpixel_bits)
