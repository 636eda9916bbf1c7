"""Where two correct implementations may differ: per-pixel bounds on the admissible colour.

``PIPELINE.md`` ("Where two correct implementations may differ") lists what the OpenGL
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
* **rounding** -- shader arithmetic and float-to-8-bit (approximate sRGB encoders: llvmpipe
  is off by one on about 7 % of values), so every admissible colour may be off by one code.

The method: rasterize every triangle twice over, once with its edges pushed **out** by the
margin (the centres it *could* cover) and once pulled **in** (the centres it *must* cover).
A pixel's candidates are the fragments that could be there and are not certainly hidden
behind a fragment that must be there; the cleared colour is a candidate where nothing must
be drawn. Each candidate is shaded with the reference's own shaders; the bounds are the
per-channel minimum and maximum candidate code, widened by one. A pixel with one certain
candidate therefore admits exactly its code +-1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .pipeline import output, raster, setup, shade
from .pipeline.render import draw_geometry, draw_offsets, fragment_shader
from .scene import Scene

#: reason flags of :attr:`Tolerance.reason`
EDGE, DEPTH = 1, 2
#: window-depth difference under which two surfaces may swap (4 steps of 24 bits)
DEPTH_SLACK = 4.0 / (1 << 24)
#: extra margin, in pixels, for triangles another implementation may clip differently
CLIP_SLACK_PX = 1.0 / 16
#: reference sub-pixel precision (its own rounding is half of one of its steps)
_OWN_STEP_PX = 1.0 / setup.ONE


@dataclass
class Tolerance:
    """Admissible colour bounds of every pixel.

    lower, upper : (H, W, 3) uint8 -- a value ``v`` is admissible iff ``lower <= v <= upper``
    reason : (H, W) uint8 -- bit flags :data:`EDGE` (a fragment near an edge is a candidate),
        :data:`DEPTH` (several surfaces within the depth resolution); 0 = exact (+-1)
    subpixel_bits : int -- the precision assumed for the implementation under test
    """

    lower: np.ndarray
    upper: np.ndarray
    reason: np.ndarray
    subpixel_bits: int

    def admits(self, image: np.ndarray) -> np.ndarray:
        """``(H, W) bool``: pixels of ``(H, W, 3) uint8`` ``image`` within the bounds."""
        return np.all((image >= self.lower) & (image <= self.upper), axis=2)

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
    # Moving each corner by delta (either axis) moves an edge function by at most
    # delta (|dx| + |dy|) for the line's shift plus as much again twice for its turn.
    perimeter1 = np.abs(np.diff(np.concatenate([x, x[:, :1]], axis=1), axis=1)).sum(1) + np.abs(
        np.diff(np.concatenate([y, y[:, :1]], axis=1), axis=1)).sum(1)
    sure_facing = np.abs(area2) > 2 * delta * perimeter1
    front = area2 < 0
    keep = (front | ~sure_facing) if scene.cull_back_faces else np.ones_like(front)
    keep &= area2 != 0
    tri, seq, x, y, area2 = tri[keep], seq[keep], x[keep], y[keep], area2[keep]
    front, sure_facing, delta = front[keep], sure_facing[keep], delta[keep]
    swap = area2 < 0
    tri, x, y = tri.copy(), x.copy(), y.copy()
    for a in (tri, x, y):
        a[swap, 1], a[swap, 2] = a[swap, 2], a[swap, 1]
    area2 = np.abs(area2)
    reach = np.ceil(3 * delta).astype(np.int64)[:, None]
    bbox = setup.pixel_bbox(np.concatenate([x - reach, x + reach], 1), np.concatenate([y - reach, y + reach], 1),
                            width, height)
    inside = (bbox[:, 0] <= bbox[:, 1]) & (bbox[:, 2] <= bbox[:, 3])
    tris = setup.Triangles(tri[inside], seq[inside], x[inside], y[inside], area2[inside], bbox[inside])
    a, b, _, _ = setup.edge_coefficients(tris)
    slack = np.ceil(3 * delta[inside, None] * (np.abs(a) + np.abs(b)) / setup.ONE).astype(np.int64)
    return tris, slack, sure_facing[inside]


def _fragments(scene: Scene, margin_px: float):
    """Yield ``(draw, geom, tris, frags, sure, bary, z)`` for every fragment that some correct
    implementation could produce, draw by draw.

    ``sure`` (F,) bool: every correct implementation covers it; ``bary`` (F, 3) float64:
    screen-space weights (slightly outside [0, 1] beyond an edge); ``z`` (F,) float64: its
    window depth, unquantised.
    """
    offsets = draw_offsets(scene)
    for d, draw in enumerate(scene.draws):
        geom = draw_geometry(scene, draw, int(offsets[d]))
        tris, slack, sure_facing = _uncertain_triangles(scene, geom, margin_px)
        if len(tris) == 0:
            continue
        for frags in raster.rasterize(tris, scene.width, slack=slack):
            sure = sure_facing[frags.tri] & np.all(frags.edge - slack[frags.tri] > 0, axis=1)
            bary = raster.barycentrics(frags, tris)
            zc = geom.win.z_win[tris.tri[frags.tri]]
            z = bary[:, 0] * zc[:, 0] + bary[:, 1] * zc[:, 1] + bary[:, 2] * zc[:, 2]
            yield draw, geom, tris, frags, sure, bary, z


def compute_tolerance(scene: Scene, subpixel_bits: int = 8) -> Tolerance:
    """Per-pixel admissible colour bounds for ``scene`` (see the module docstring)."""
    margin = _margin_px(subpixel_bits)
    n = scene.width * scene.height

    # pass 1: what certainly blocks each pixel (nearest sure depth; or, depth test off,
    # the latest sure submission, which paints over everything before it)
    if scene.depth_test:
        blocker = np.full(n, np.inf)
        for *_, frags, sure, _bary, z in _fragments(scene, margin):
            np.minimum.at(blocker, frags.pix[sure], z[sure])
    else:
        blocker = np.full(n, -1, dtype=np.int64)
        for _d, _g, tris, frags, sure, _b, _z in _fragments(scene, margin):
            np.maximum.at(blocker, frags.pix[sure], tris.seq[frags.tri[sure]])

    # pass 2: shade every candidate that the blocker does not certainly hide
    lo = np.full((n, 3), 255, dtype=np.int16)
    hi = np.zeros((n, 3), dtype=np.int16)
    reason = np.zeros(n, dtype=np.uint8)
    n_sure = np.zeros(n, dtype=np.int32)
    for draw, geom, tris, frags, sure, bary, z in _fragments(scene, margin):
        if scene.depth_test:
            cand = z <= blocker[frags.pix] + 2 * DEPTH_SLACK
        else:
            cand = tris.seq[frags.tri] >= blocker[frags.pix]
        if not np.any(cand):
            continue
        pix, corners = frags.pix[cand], tris.tri[frags.tri[cand]]
        weights = shade.perspective_weights(bary[cand], geom.win.inv_w[corners])
        colour = output.clamp01(fragment_shader(scene, draw)(shade.interpolate(weights, geom.varyings_at(corners))))
        code = output.encode(colour, scene.srgb).astype(np.int16)
        np.minimum.at(lo, pix, code)
        np.maximum.at(hi, pix, code)
        np.maximum.at(reason, pix[~sure[cand]], np.uint8(EDGE))
        np.add.at(n_sure, pix[sure[cand]], 1)
    if scene.depth_test:
        reason[n_sure > 1] |= DEPTH
    # where nothing must be drawn, the cleared colour may show
    unblocked = ~np.isfinite(blocker) if scene.depth_test else blocker < 0
    clear = output.encode(output.clamp01(scene.clear_color), scene.srgb).astype(np.int16)
    lo[unblocked] = np.minimum(lo[unblocked], clear)
    hi[unblocked] = np.maximum(hi[unblocked], clear)

    h, w = scene.height, scene.width
    return Tolerance(
        lower=np.clip(lo - 1, 0, 255).astype(np.uint8).reshape(h, w, 3),
        upper=np.clip(hi + 1, 0, 255).astype(np.uint8).reshape(h, w, 3),
        reason=reason.reshape(h, w),
        subpixel_bits=subpixel_bits,
    )


