"""Where two correct implementations may differ: per-pixel bounds on the admissible colour.

``docs/PIPELINE.md`` ("Where two correct implementations may differ") lists what the OpenGL
specification leaves to the implementation. For every pixel this module works out which
values a correct implementation could legally put there:

* **edges** -- another implementation snaps vertices with its own sub-pixel precision
  (``subpixel_bits``: 8 by default, 4 on some hardware) and float rounding, so each edge
  may move by up to a step. A pixel centre that close to an edge may flip. A triangle that a
  GPU may clip differently (one crossing the near or far plane, or with a corner outside
  the viewport: llvmpipe clips all six planes, without a guard band) gets a wider margin.
  A sliver whose facing a step could flip counts as uncertain wholesale.
* **depth** -- surfaces whose depths lie within the depth buffer's resolution (plus
  interpolation rounding, :data:`DEPTH_SLACK`) may swap which one wins.
* **interpolation** -- an implementation may set up its attribute planes on unsnapped
  corners (llvmpipe does) or on its own snapped ones, so the centre's barycentrics differ;
  on tiny triangles with very different corner normals that changes the colour. Its
  snapped corners are any it can reach: each coordinate on the nearest point of its grid,
  or on either neighbour where its float position may fall on either side of a half-way
  point (within the viewport transform's float rounding, :data:`VIEWPORT_ROUNDING`).
* **rounding** -- shader arithmetic and float-to-8-bit (approximate sRGB encoders: llvmpipe
  is off by one on about 7 % of values; GL allows either of the two closest codes), so
  every admissible colour may be off by one code (plus :data:`ARITHMETIC_CODES`).

``softraster.variants`` lists the legal behaviours this covers; ``tests/test_legal_variants.py``
renders the figures and random scenes with the reference switched to each of them.

The method: rasterize every triangle twice over, once with its edges pushed **out** by the
margin (the centres it *could* cover) and once pulled **in** (the centres it *must* cover).
A pixel's candidates are the fragments that could be there and are not certainly hidden
behind a fragment that must be there; the cleared colour is a candidate where nothing must
be drawn. Each candidate is shaded with the reference's own shaders; the bounds are the
per-channel span of the candidates' exact (unrounded) codes, widened by one code and a
sixteenth each side (:data:`ROUNDING_CODES`, :data:`ARITHMETIC_CODES`). A pixel with one
certain candidate therefore admits at most its code +-1 (often only two values: the exact
code ``123.3`` admits 123 and 124).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .pipeline import output, raster, setup, shade
from .pipeline.render import draw_bounds, draw_geometry, draw_offsets, draw_outside_frustum, fragment_shader
from .scene import Scene

#: reason flags of :attr:`Tolerance.reason`
EDGE, DEPTH, INTERP = 1, 2, 4
#: window-depth rounding another implementation may differ by (4 steps of 24 bits); the
#: depth plane's move with the snapped corners comes on top, per triangle
DEPTH_SLACK = 4.0 / (1 << 24)
#: how far (in 8-bit codes) an encoder may land from the exact, unrounded code
ROUNDING_CODES = 1.0
#: how far (in codes) another implementation's exact code may lie beyond the span the
#: candidates give: its shader arithmetic (float64 or fused operations instead of the
#: reference's float32) and its own float corners (within the viewport rounding of the
#: reference's) when it sets up on float corners. The figures need 0.02 (an encoder that
#: always picks the farther of the two closest codes exposes it); any value under 1/2
#: keeps a pixel with one certain candidate at its code and at most one more each side
ARITHMETIC_CODES = 0.0625
#: sample jitter (in reference steps) covering float rounding of the attribute set-up
INTERP_REACH_STEPS = 0.125
#: extra margin, in pixels, for triangles another implementation may clip differently
CLIP_SLACK_PX = 1.0 / 64
#: how far (relative to ``|c_win - W/2| + |c_win|``) two correct float viewport transforms
#: of one clip position may land apart: each of ``(x/w + 1) W/2``, ``x (1/w) W/2 + W/2`` and
#: its fused multiply-add is within ``2**-24 (3 |c_win - W/2| + 2 |c_win|)`` of the exact value
VIEWPORT_ROUNDING = 5.0 * 2.0 ** -24
#: reference sub-pixel precision (its own rounding is half of one of its steps)
_OWN_STEP_PX = 1.0 / setup.ONE


@dataclass
class Tolerance:
    """Admissible colour bounds of every pixel.

    lower, upper : (H, W, 3) uint8 -- a value ``v`` is admissible iff ``lower <= v <= upper``
    reason : (H, W) uint8 -- bit flags :data:`EDGE` (a fragment near an edge is a candidate),
        :data:`DEPTH` (several surfaces within the depth resolution), :data:`INTERP` (the
        colour changes within the attribute-setup margin); 0 = exact (+-1)
    subpixel_bits : int -- the precision assumed for the implementation under test
    """

    lower: np.ndarray
    upper: np.ndarray
    reason: np.ndarray
    subpixel_bits: int

    def admits(self, image: np.ndarray) -> np.ndarray:
        """``(H, W) bool``: pixels of ``(H, W, 3) uint8`` ``image`` within the bounds."""
        ok = (image >= self.lower) & (image <= self.upper)
        return ok[..., 0] & ok[..., 1] & ok[..., 2]  # (np.all over 3 channels is slower)

    def loose(self) -> np.ndarray:
        """``(H, W) bool``: pixels that admit more than +-1 around one value."""
        return np.any(self.upper.astype(np.int16) - self.lower.astype(np.int16) > 2, axis=2)


def _margin_px(subpixel_bits: int) -> float:
    """How far an edge may move: one step of the implementation under test, plus half a step
    of the reference's own rounding."""
    if not 1 <= subpixel_bits <= 16:
        raise ValueError(f"subpixel_bits must be in 1..16, got {subpixel_bits}")
    return 2.0 ** -subpixel_bits + 0.5 * _OWN_STEP_PX


def _uncertain_triangles(scene: Scene, geom, margin_px: float):
    """Set up a draw's triangles for the tolerant pass.

    Returns ``(tris, slack, sure_facing)``: triangles oriented like
    :func:`~softraster.pipeline.setup.setup_triangles` does, with bounding boxes widened by
    the margin; ``slack`` (T, 3) int64, how far each edge function may move; and whether
    the triangle's facing is certain.
    """
    win, width, height = geom.win, scene.width, scene.height
    keep = np.all(win.valid[geom.tri], axis=1)
    tri, seq = geom.tri[keep], geom.seq[keep]
    x, y = win.x_fix[tri], win.y_fix[tri]
    # corners outside the viewport: a GPU without a guard band clips these
    outside = np.any((x < 0) | (x > width * setup.ONE) | (y < 0) | (y > height * setup.ONE), axis=1)
    delta = np.where(geom.clipped[keep] | outside, margin_px + CLIP_SLACK_PX, margin_px) * setup.ONE
    area2 = setup.doubled_area(x, y)
    # Moving each corner by delta (either axis) changes the doubled area by at most
    # 2 delta times the L1 perimeter: a sliver under that may flip facing.
    perimeter1 = np.abs(np.diff(np.concatenate([x, x[:, :1]], axis=1), axis=1)).sum(1) + np.abs(
        np.diff(np.concatenate([y, y[:, :1]], axis=1), axis=1)).sum(1)
    sure_facing = np.abs(area2) > 2 * delta * perimeter1
    front = area2 < 0
    keep = (front | ~sure_facing) if scene.cull_back_faces else np.ones_like(front)
    keep &= area2 != 0
    tri, seq, x, y, area2 = tri[keep], seq[keep], x[keep], y[keep], area2[keep]
    front, sure_facing, delta = front[keep], sure_facing[keep], delta[keep]
    setup.swap_corners(front, tri, x, y)  # (fresh arrays: boolean indexing copied them)
    area2 = np.abs(area2)
    reach = np.ceil(3 * delta).astype(np.int64)[:, None]
    bbox = setup.pixel_bbox(np.concatenate([x - reach, x + reach], 1), np.concatenate([y - reach, y + reach], 1),
                            width, height)
    inside = (bbox[:, 0] <= bbox[:, 1]) & (bbox[:, 2] <= bbox[:, 3])
    # shared edges between triangles that are drawn for sure (a sliver of uncertain facing
    # may vanish, leaving a gap)
    shared = np.zeros(x.shape, dtype=bool)
    shared[sure_facing] = _shared_edges(x[sure_facing], y[sure_facing])
    shared = shared[inside]
    tris = setup.Triangles(tri[inside], seq[inside], x[inside], y[inside], area2[inside], bbox[inside])
    return tris, delta[inside], sure_facing[inside], shared


def _shared_edges(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(T, 3) bool``: edge ``i`` (as :func:`~softraster.pipeline.setup.edge_coefficients`
    numbers them) is also an edge of another of these triangles, run the other way.

    Such an edge lies inside a surface: whichever way a correct implementation snaps it, the
    centres beside it are covered by one of the two triangles (the fill rule is
    watertight), so neither the clear colour nor a surface behind can show there. Edges are
    keyed by their snapped corners (a soup's shared corners snap alike) through a 64-bit
    hash of both ends.
    """
    off = np.int64(1 << 26)  # corners lie within +-2**26 fixed-point steps (the guard band)

    def point(px, py):
        return ((px + off).astype(np.uint64) << np.uint64(27)) | (py + off).astype(np.uint64)

    start = point(np.roll(x, -1, axis=1), np.roll(y, -1, axis=1))
    end = point(np.roll(x, -2, axis=1), np.roll(y, -2, axis=1))
    mix = np.uint64(0x9E3779B97F4A7C15)
    with np.errstate(over="ignore"):
        forward = start * mix ^ end
        backward = end * mix ^ start
    return np.isin(forward, backward)


@dataclass
class _Batch:
    """Fragments some correct implementation could produce, from one draw.

    sure : (F,) bool -- every correct implementation covers the centre with this triangle
    blocks : (F,) bool -- ... with this triangle or its neighbour across a shared edge
    bary : (F, 3) float64 -- screen-space weights (slightly outside [0, 1] beyond an edge)
    z : (F,) float64 -- window depth, unquantised
    z_slack : (F,) float64 -- how far another implementation's depth may lie from ``z``
    jitter : (a, b, reach) -- the fragments' edge coefficients ((F, 3) int64) and how far
        (fixed point, (F,) float64) the sample may effectively sit from the centre when
        another implementation sets up its attribute planes
    """

    draw: object
    geom: object
    tris: setup.Triangles
    frags: raster.Fragments
    sure: np.ndarray
    blocks: np.ndarray
    bary: np.ndarray
    z: np.ndarray
    z_slack: np.ndarray
    jitter: np.ndarray


def _window_pad(margin_px: float) -> int:
    """How far (fixed point) beyond a window a triangle may lie and still matter to its
    pixels: a widened box reaches 3 deltas beyond the corners, an edge near a centre lies
    within 3 (|a| + |b|) / |(a, b)| <= 3 sqrt(2) deltas of it; a pixel more covers float slop."""
    return int(np.ceil(5 * (margin_px + CLIP_SLACK_PX) * setup.ONE)) + setup.ONE


def window_planes(scene: Scene, window, pad: int) -> np.ndarray:
    """``(4, 4) float32`` clip-space planes (inside: ``p . (x, y, z, w) >= 0``) around the
    centres of ``window`` (``x0, x1, y0, y1``, inclusive pixels, row 0 at the top) widened by
    ``pad`` (fixed point). A draw whose bounding box lies outside one of them
    (:func:`~softraster.pipeline.clip.bounds_outside_frustum`) reaches no pixel of the
    window: every point the rasterizer sees has ``w > 0``, where ``x - x_ndc w < 0`` means
    left of ``x_ndc``."""
    x0, x1, y0, y1 = window
    w, h, pad_px = scene.width, scene.height, pad / setup.ONE
    left, right = 2 * (x0 + 0.5 - pad_px) / w - 1, 2 * (x1 + 0.5 + pad_px) / w - 1
    bottom, top = 1 - 2 * (y1 + 0.5 + pad_px) / h, 1 - 2 * (y0 + 0.5 - pad_px) / h  # GL's y points up
    return np.array([[1, 0, 0, -left], [-1, 0, 0, right], [0, 1, 0, -bottom], [0, -1, 0, top]], np.float32)


def draws_near_window(scene: Scene, window, pad: int) -> set:
    """Indices of the draws whose bounding box may reach :func:`window_planes` (``window``
    widened by ``pad``, fixed point); the others cannot cover a centre there."""
    planes = window_planes(scene, window, pad)
    return {d for d, (draw, box) in enumerate(zip(scene.draws, draw_bounds(scene)))
            if not draw_outside_frustum(scene, draw, box, planes)}


def _draws_reaching(scene: Scene, window, subpixel_bits: int) -> set:
    """:func:`draws_near_window` of ``window`` widened by the tolerant rasterization's reach."""
    return draws_near_window(scene, window, _window_pad(_margin_px(subpixel_bits)))


def _near_window(geom, window, margin_px: float):
    """``geom`` with only the triangles whose snapped corners come near ``window`` (``x0, x1,
    y0, y1``, inclusive pixels): every triangle whose widened box reaches a centre inside
    it, and every neighbour across an edge that passes that close (so that
    :func:`_shared_edges` finds the same pairs there as on the whole draw)."""
    x0, x1, y0, y1 = window
    pad = _window_pad(margin_px)
    near = np.ones(geom.tri.shape[0], dtype=bool)
    for v, lo, hi in ((geom.win.x_fix, x0, x1), (geom.win.y_fix, y0, y1)):
        a, b, c = v[geom.tri[:, 0]], v[geom.tri[:, 1]], v[geom.tri[:, 2]]
        near &= np.minimum(np.minimum(a, b), c) <= hi * setup.ONE + setup.HALF + pad
        near &= np.maximum(np.maximum(a, b), c) >= lo * setup.ONE + setup.HALF - pad
    return replace(geom, tri=geom.tri[near], seq=geom.seq[near], clipped=geom.clipped[near])


def _within(window, tris: setup.Triangles, *per_triangle: np.ndarray):
    """Clip the triangles' pixel boxes to ``window`` (``x0, x1, y0, y1``, inclusive) and drop
    those left empty; ``per_triangle`` arrays are filtered alike. Returns ``(tris, *arrays)``."""
    x0, x1, y0, y1 = window
    box = tris.bbox.copy()
    box[:, 0], box[:, 1] = np.maximum(box[:, 0], x0), np.minimum(box[:, 1], x1)
    box[:, 2], box[:, 3] = np.maximum(box[:, 2], y0), np.minimum(box[:, 3], y1)
    keep = (box[:, 0] <= box[:, 1]) & (box[:, 2] <= box[:, 3])
    kept = setup.Triangles(tris.tri[keep], tris.seq[keep], tris.x[keep], tris.y[keep], tris.area2[keep], box[keep])
    return (kept, *(a[keep] for a in per_triangle))


def _fragments(scene: Scene, subpixel_bits: int, window=None, reaching: set | None = None):
    """Yield a :class:`_Batch` per chunk of every draw's tolerant rasterization (of the
    pixel centres inside ``window``, ``x0, x1, y0, y1`` inclusive, if given; ``reaching``:
    :func:`_draws_reaching` of it, if the caller has it)."""
    margin_px = _margin_px(subpixel_bits)
    offsets = draw_offsets(scene)
    if window is not None and reaching is None:
        reaching = _draws_reaching(scene, window, subpixel_bits)
    for d, draw in enumerate(scene.draws):
        if reaching is not None and d not in reaching:  # it cannot reach the window: no geometry needed
            continue
        geom = draw_geometry(scene, draw, int(offsets[d]))
        if window is not None:
            geom = _near_window(geom, window, margin_px)
        tris, delta, sure_facing, shared = _uncertain_triangles(scene, geom, margin_px)
        if window is not None:
            tris, delta, sure_facing, shared = _within(window, tris, delta, sure_facing, shared)
        if len(tris) == 0:
            continue
        a, b, _, _ = setup.edge_coefficients(tris)
        # moving each corner by delta moves an edge function by at most delta (|a| + |b|)
        # for the line's shift, and as much again twice for its turn
        slack = np.ceil(3 * delta[:, None] * (np.abs(a) + np.abs(b))).astype(np.int64)
        # attribute planes: corners off by the interpolation reach (plus, where a GPU may
        # clip differently, the clipping margin)
        reach = INTERP_REACH_STEPS + (delta - margin_px * setup.ONE)
        # depth planes move with the corners too: by the depth gradient times the margin
        z_corner = geom.win.z_win[tris.tri].astype(np.float64)
        grad = (np.abs((a * z_corner).sum(axis=1)) + np.abs((b * z_corner).sum(axis=1))) / tris.area2
        z_slack = DEPTH_SLACK + 2 * delta * grad
        for frags in raster.rasterize(tris, scene.width, slack=slack):
            t = frags.tri
            clear_of_edges = frags.edge - slack[t] > 0
            sure = sure_facing[t] & np.all(clear_of_edges, axis=1)
            # drawn for sure by this triangle or its neighbour across a shared edge: the
            # centre is inside this triangle and near that one edge only (near a corner, a
            # third triangle, perhaps culled, may own it)
            near = ~clear_of_edges
            blocks = sure | (sure_facing[t] & np.all(frags.edge >= 0, axis=1) & (near.sum(axis=1) == 1)
                             & ~np.any(near & ~shared[t], axis=1))
            bary = raster.barycentrics(frags, tris)
            zc = geom.win.z_win[tris.tri[t]]
            z = bary[:, 0] * zc[:, 0] + bary[:, 1] * zc[:, 1] + bary[:, 2] * zc[:, 2]
            yield _Batch(draw, geom, tris, frags, sure, blocks, bary, z, z_slack[t], (a[t], b[t], reach[t]))


def _snap_choices(c_win: np.ndarray, half: float, subpixel_bits: int):
    """Where a correct implementation may snap window coordinates ``(C, 3) float32`` (GL
    orientation; ``half`` = W/2 or H/2): ``(first, second, both)``, grid points in pixels,
    ``(C, 3) float64``, and ``(C, 3) bool`` where both are reachable.

    Its own float window position lies within :data:`VIEWPORT_ROUNDING` of the reference's:
    where that window holds a half-way point of its grid, it may snap to either neighbour
    (``first`` is the lower one, ``second`` the upper), whatever it does with exact halves;
    elsewhere only to the nearest (``first``; ``second`` is then unused).
    """
    grid = float(1 << subpixel_bits)
    c = c_win.astype(np.float64)
    scaled = c * grid
    below = np.floor(scaled)
    reach = VIEWPORT_ROUNDING * (np.abs(c - half) + np.abs(c)) * grid
    both = np.abs(scaled - below - 0.5) <= reach
    return np.where(both, below, np.rint(scaled)) / grid, (below + 1) / grid, both


def _code_range(scene: Scene, batch: _Batch, cand: np.ndarray, subpixel_bits: int):
    """Unrounded codes ``(umin, umax)``, each ``(C, 3) float64``, of the candidate fragments.

    The attributes are evaluated with the barycentrics of the centre

    * in the triangle as the reference snaps it, also with the sample moved by
      :data:`INTERP_REACH_STEPS` of a step in x and y (float rounding of the vertex stage;
      barycentrics are affine in the sample, so the box's corners bound them);
    * in the triangle of unsnapped float corners (llvmpipe, like many GPUs, sets up its
      attribute planes on those);
    * in every triangle the implementation under test may snap (``subpixel_bits``): each
      corner coordinate on its nearest grid point, or on either neighbour where the float
      position is within the viewport transform's rounding of a half-way point
      (:func:`_snap_choices`): up to 2**6 triangles, one per combination.

    That matters on tiny triangles whose corners' normals differ a lot: the Armadillo's
    creases, the roll's 0.02 px triangles.
    """
    geom, tris = batch.geom, batch.tris
    t = batch.frags.tri[cand]
    corners = tris.tri[t]
    inv_w, varyings = geom.win.inv_w[corners], geom.varyings_at(corners)
    shader = fragment_shader(scene, batch.draw)
    umin = np.full((t.size, 3), np.inf)
    umax = np.full((t.size, 3), -np.inf)

    def widen(bary, rows=slice(None)):
        # float corners of a degenerate triangle give non-finite barycentrics: the shaded
        # colour is then NaN, clamped to 0 (a wider bound, not a wrong one); the
        # floating-point warnings on the way say nothing the user can act on
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            weights = shade.perspective_weights(np.nan_to_num(bary), inv_w[rows])
            u = output.exact_codes(output.clamp01(shader(shade.interpolate(weights, varyings[rows]))), scene.srgb)
        umin[rows] = np.minimum(umin[rows], u)
        umax[rows] = np.maximum(umax[rows], u)

    # the reference's triangle, the sample jittered
    a, b, reach = (v[cand] for v in batch.jitter)
    area2 = tris.area2[t, None].astype(np.float64)
    edge = batch.frags.edge[cand].astype(np.float64)
    for sx, sy in ((0, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)):
        widen((edge + (a * sx + b * sy) * reach[:, None]) / area2)
    # float corners (the centre in pixels, image orientation)
    pix = batch.frags.pix[cand]
    px, py = pix % scene.width + 0.5, pix // scene.width + 0.5
    x_win, y_win = geom.win.x_win[corners], geom.win.y_win[corners]
    widen(raster.point_barycentrics(px, py, x_win, scene.height - y_win.astype(np.float64)))
    # every snapping the implementation under test may reach: combination m takes the
    # second choice of the coordinates whose bits are set (all of them ambiguous)
    first_x, second_x, both_x = _snap_choices(x_win, scene.width / 2, subpixel_bits)
    first_y, second_y, both_y = _snap_choices(y_win, scene.height / 2, subpixel_bits)
    first = np.concatenate([first_x, scene.height - first_y], axis=1)  # (C, 6): x0 x1 x2 y0 y1 y2, image
    second = np.concatenate([second_x, scene.height - second_y], axis=1)
    both = np.concatenate([both_x, both_y], axis=1) @ (1 << np.arange(6))
    present = int(np.bitwise_or.reduce(both)) if both.size else 0
    for sub in range(64):
        if sub & ~present:
            continue
        rows = np.flatnonzero((both & sub) == sub)
        if rows.size:
            snapped = np.where((sub >> np.arange(6)) & 1 == 1, second[rows], first[rows])
            bary = raster.point_barycentrics(px[rows], py[rows], snapped[:, :3], snapped[:, 3:])
            # a snapping that collapses the triangle to zero area (non-finite barycentrics)
            # draws nothing: it adds no candidate colour (what shows instead is bounded by
            # the edge margin, which already makes the fragment unsure)
            drawn = np.all(np.isfinite(bary), axis=1)
            widen(bary[drawn], rows[drawn])
    return umin, umax


def _window_box(scene: Scene, window):
    """``(x0, y0, width, height)`` of ``window`` (``x0, x1, y0, y1`` inclusive; ``None``: the
    frame), checked to be a non-empty box inside the frame."""
    if window is None:
        return 0, 0, scene.width, scene.height
    x0, x1, y0, y1 = (int(v) for v in window)
    if not (0 <= x0 <= x1 < scene.width and 0 <= y0 <= y1 < scene.height):
        raise ValueError(f"window {tuple(window)} (x0, x1, y0, y1) is not a box inside the "
                         f"{scene.width}x{scene.height} frame")
    return x0, y0, x1 - x0 + 1, y1 - y0 + 1


def compute_tolerance(scene: Scene, subpixel_bits: int = 8, *, window=None) -> Tolerance:
    """Per-pixel admissible colour bounds for ``scene`` (see the module docstring).

    ``window`` (``x0, x1, y0, y1``, inclusive pixel indices, row 0 at the top) gives the
    bounds of that part of the frame only, ``(y1 - y0 + 1, x1 - x0 + 1, ...)`` arrays, from
    the triangles that can reach it: the same as the whole frame's there (a pixel's bounds
    depend on its own fragments only), at a fraction of the cost for a small window.
    """
    _margin_px(subpixel_bits)  # validates
    _, _, w, h = _window_box(scene, window)  # (validates the window)
    n, local = w * h, _window_index(scene, window)
    reaching = None if window is None else _draws_reaching(scene, window, subpixel_bits)  # (once for both passes)
    blocker = _blockers(scene, subpixel_bits, window, reaching)

    # pass 2: shade every candidate that the blocker does not certainly hide; keep the
    # range of unrounded codes (u) they span
    lo, hi, reason, n_sure = _pass2_buffers(n)
    for bt in _fragments(scene, subpixel_bits, window, reaching):
        pix = local(bt.frags.pix)
        cand = _candidates(scene, bt, blocker, pix)
        if not np.any(cand):
            continue
        umin, umax = _code_range(scene, bt, cand, subpixel_bits)
        pix = pix[cand]
        np.minimum.at(lo, pix, umin)
        np.maximum.at(hi, pix, umax)
        np.bitwise_or.at(reason, pix[np.any(umax - umin > 0.5, axis=1)], np.uint8(INTERP))
        np.bitwise_or.at(reason, pix[~bt.sure[cand]], np.uint8(EDGE))
        np.add.at(n_sure, pix[bt.sure[cand]], 1)
    return _finish(scene, blocker, lo, hi, reason, n_sure, (h, w), subpixel_bits)


def _window_index(scene: Scene, window):
    """``local(pix)``: frame pixel indices -> indices in ``window``'s box, row by row (the
    frame's own for ``window=None``)."""
    x0, y0, w, _ = _window_box(scene, window)
    if window is None:
        return lambda pix: pix
    return lambda pix: (pix // scene.width - y0) * w + (pix % scene.width - x0)


def _blockers(scene: Scene, subpixel_bits: int, window=None, reaching: set | None = None) -> np.ndarray:
    """Pass 1 of :func:`compute_tolerance`: what certainly blocks each pixel of ``window``
    (``(h * w,)``, indexed as :func:`_window_index`): the nearest sure fragment's depth key;
    where only "one of two neighbours across a shared edge" is sure, the farthest fragment
    that may be there. (Depth test off: the latest sure submission index, which paints over
    everything before it; for a pair, the earliest that may be there.)"""
    depth_test = scene.depth_test
    _, _, w, h = _window_box(scene, window)
    local = _window_index(scene, window)
    paired, blocker, farthest = _pass1_buffers(w * h, depth_test)
    for bt in _fragments(scene, subpixel_bits, window, reaching):
        pix, unsure = local(bt.frags.pix), ~bt.sure
        paired[pix[bt.blocks & unsure]] = True
        key = bt.z + bt.z_slack if depth_test else bt.tris.seq[bt.frags.tri]  # as deep as it may be
        if depth_test:
            np.minimum.at(blocker, pix[bt.sure], key[bt.sure])
            np.maximum.at(farthest, pix[unsure], key[unsure])
        else:
            np.maximum.at(blocker, pix[bt.sure], key[bt.sure])
            np.minimum.at(farthest, pix[unsure], key[unsure])
    _resolve_pairs(blocker, farthest, paired, depth_test)
    return blocker


def _candidates(scene: Scene, bt: _Batch, blocker: np.ndarray, pix: np.ndarray) -> np.ndarray:
    """Pass 2's selection: ``(F,) bool``, the fragments of ``bt`` (at ``pix``, indices into
    ``blocker``) that :func:`_blockers` does not certainly hide."""
    if scene.depth_test:
        return bt.z - bt.z_slack <= blocker[pix]  # may be nearer than what surely blocks
    return bt.tris.seq[bt.frags.tri] >= blocker[pix]


def _pass1_buffers(n: int, depth_test: bool):
    """Pass 1's per-pixel ``(paired, blocker, farthest)``, each ``(n,)``: no pair, nothing
    blocks (depth test: ``inf`` / ``-inf`` float64 depths; else ``-1`` / max int64
    submission indices)."""
    paired = np.zeros(n, dtype=bool)
    if depth_test:
        return paired, np.full(n, np.inf), np.full(n, -np.inf)
    return paired, np.full(n, -1, dtype=np.int64), np.full(n, np.iinfo(np.int64).max)


def _resolve_pairs(blocker: np.ndarray, farthest: np.ndarray, paired: np.ndarray, depth_test: bool) -> None:
    """Where only a pair of neighbours must be drawn, the farthest (depth test off: the
    earliest) fragment that may be there blocks, if it blocks less; in place."""
    if depth_test:
        blocker[paired] = np.minimum(blocker[paired], farthest[paired])
    else:
        blocker[paired] = np.maximum(blocker[paired], farthest[paired])


def _pass2_buffers(n: int):
    """Pass 2's per-pixel ``(lo, hi)`` ``(n, 3) float64`` code spans (empty), ``reason``
    ``(n,) uint8`` and ``n_sure`` ``(n,) int32`` (sure candidates)."""
    return np.full((n, 3), np.inf), np.full((n, 3), -np.inf), np.zeros(n, dtype=np.uint8), np.zeros(n, dtype=np.int32)


def _finish(scene: Scene, blocker: np.ndarray, lo: np.ndarray, hi: np.ndarray, reason: np.ndarray,
            n_sure: np.ndarray, shape: tuple, subpixel_bits: int) -> Tolerance:
    """The bounds from pass 2's spans: the depth reason, the clear colour where nothing
    must be drawn, the rounding allowance; ``shape`` is ``(h, w)``."""
    if scene.depth_test:
        reason[n_sure > 1] |= DEPTH
    # where nothing must be drawn, the cleared colour may show
    unblocked = ~np.isfinite(blocker) if scene.depth_test else blocker < 0
    clear = output.exact_codes(output.clamp01(scene.clear_color)[None], scene.srgb)
    lo[unblocked] = np.minimum(lo[unblocked], clear)
    hi[unblocked] = np.maximum(hi[unblocked], clear)

    h, w = shape
    return Tolerance(
        # an encoder may be off by one near a rounding boundary: admit every code within one
        # of the span (an exact pixel then admits its code and at most one more each side)
        lower=np.clip(np.ceil(lo - (ROUNDING_CODES + ARITHMETIC_CODES)), 0, 255).astype(np.uint8).reshape(h, w, 3),
        upper=np.clip(np.floor(hi + (ROUNDING_CODES + ARITHMETIC_CODES)), 0, 255).astype(np.uint8).reshape(h, w, 3),
        reason=reason.reshape(h, w),
        subpixel_bits=subpixel_bits,
    )
