"""The history of one pixel: what every stage of the reference did there, and why.

Like the pixel history of RenderDoc or PIX, on the CPU: :func:`explain` lists, for one
pixel (row 0 at the top), the cleared value; every triangle whose coverage reached the
pixel centre, in submission order, with what the rasterizer and the fragment shader
computed for it and how the depth test went against the buffer at that moment; the
triangles that were culled or clipped away there; the final value; the admissible bounds
(:mod:`softraster.tolerance`) with the fragments that make them wider than +-1; and,
given another image, whether its value is admissible.

Nothing here re-implements a stage: the draw's geometry comes from
:func:`~softraster.pipeline.render.draw_geometry`, coverage from the pipeline's
``setup`` and ``raster`` run on the few triangles whose pixel box holds the pixel, depth
from ``raster.depth24`` and ``depth.depth_test``, colour from the draw's own fragment
shader and ``output``; the bounds are :func:`~softraster.tolerance.compute_tolerance`
restricted to the pixel. One pixel of figure 3 (172,972 triangles) takes a fraction of a
second.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np

from . import tolerance as tol
from .crosscheck import CLASSES, classify
from .pipeline import clip, depth, output, raster, setup, shade, vertex
from .pipeline.render import draw_geometry, draw_offsets, fragment_shader
from .scene import Scene

#: reason flag -> name, as the cross-check names its classes
REASONS = {tol.EDGE: "edge", tol.DEPTH: "depth", tol.INTERP: "interpolation"}


@dataclass
class Corner:
    """One corner of a set-up triangle (in the order the rasterizer uses).

    vertex : index among the draw's vertices (at or beyond the mesh's count: made by clipping)
    x, y : snapped window position in pixels, image orientation (y down, row 0 at the top)
    z : window depth; bary : its screen-space barycentric weight at the pixel centre
    """

    vertex: int
    x: float
    y: float
    z: float
    bary: float


@dataclass
class Fragment:
    """A triangle whose coverage reached the pixel centre.

    draw, triangle : the draw's index in the scene, the triangle's index in its mesh
    seq : its submission index in the frame (``Frame.primitive``'s number)
    piece : the triangle was clipped (at the near or far plane, or the guard band) and this
        is one of its pieces
    depth, depth24 : screen-linear window depth, and as the 24-bit buffer quantises it
    color, normal : the interpolated (perspective-correct) v2fColor and v2fNormal
    shader_output : the fragment shader's oColor (float32, before the colour buffer clamps)
    code : the 8-bit value it would store (clamped, sRGB-encoded when sRGB is on)
    depth_test : "passed", "failed", or "off" (GL_DEPTH_TEST off: every fragment is
        written); ``held`` what the pixel held when the fragment arrived: ``[draw,
        triangle]`` or ``None`` for the clear; ``held_depth24`` the depth buffer's value
        then (``2**24 - 1`` cleared; ``None`` with the test off)
    """

    draw: int
    triangle: int
    seq: int
    piece: bool
    corners: list
    depth: float
    depth24: int
    color: list
    normal: list
    shader_output: list
    code: list
    depth_test: str
    held: list | None
    held_depth24: int | None


@dataclass
class Skipped:
    """A triangle that would have reached the pixel but did not draw it.

    why : "culled" (back face, culling on), "clipped away" (the part over the pixel lies
        in front of the near plane or beyond the far plane) or "near miss" (the centre lies
        outside it, or on an edge the tie rule gives to its neighbour, within the margin by
        which another implementation's snapping may move the edge)
    detail : one line saying so, with numbers
    steps : for a near miss, how far the centre lies outside its nearest edge, in the
        reference's sub-pixel steps (1/256 px; 0: on the edge)
    """

    draw: int
    triangle: int
    why: str
    detail: str
    steps: float | None = None


@dataclass
class Candidate:
    """A fragment the tolerance model considers at this pixel (``tolerance._fragments``).

    sure : every correct implementation covers the centre with this triangle
    edge_steps : signed distance of the centre from the triangle's nearest edge, in the
        reference's sub-pixel steps (1/256 px), positive inside: a near miss is negative
    depth_lo, depth_hi : the window depths a correct implementation may give it
    code_lo, code_hi : per channel, the unrounded 8-bit codes its colour spans over the
        attribute set-up variants :func:`~softraster.tolerance._code_range` evaluates
        (snapped corners with sample jitter, unsnapped corners, every snapping the
        implementation under test may reach)
    code_unsnapped : the code with the attributes set up on the unsnapped corners (as
        llvmpipe does), for comparison with the reference's
    """

    draw: int
    triangle: int
    sure: bool
    edge_steps: float
    depth_lo: float
    depth_hi: float
    code_lo: list
    code_hi: list
    code_unsnapped: list


@dataclass
class Bounds:
    """What a correct implementation may put in the pixel (:class:`~softraster.tolerance.Tolerance`).

    lower, upper : per channel, inclusive; reasons : names of the tolerance's flags set
    (edge, depth, interpolation; none: exact up to +-1 rounding); notes : one line per
    reason naming the fragments behind it; candidates : every fragment considered
    """

    lower: list
    upper: list
    subpixel_bits: int
    reasons: list
    notes: list
    candidates: list


@dataclass
class Against:
    """Another image's value at the pixel and the cross-check's verdict on it."""

    name: str
    value: list
    admissible: bool
    classification: str
    why: str


@dataclass
class PixelHistory:
    """Everything :func:`explain` found for pixel ``(x, y)`` (row 0 at the top)."""

    x: int
    y: int
    width: int
    height: int
    clear_code: list
    fragments: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    final_code: list | None = None
    final_from: list | None = None  # [draw, triangle] that wrote the final value; None: the clear
    bounds: Bounds | None = None
    against: Against | None = None

    def to_dict(self) -> dict:
        """Plain lists, numbers and strings only (``json.dumps`` takes it as it is)."""
        return asdict(self)

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    def format_text(self) -> str:
        """The history as a few readable lines per event."""
        return "\n".join(_text_lines(self))

    __str__ = format_text


def explain(scene: Scene, x: int, y: int, against=None, against_name: str = "image",
            subpixel_bits: int = 8) -> PixelHistory:
    """The history of pixel ``(x, y)`` (column, row; row 0 at the top) of ``scene``'s reference.

    Parameters
    ----------
    against : (H, W, 3) uint8 image, optional -- another render of ``scene`` (row 0 at the
        top): the history then says whether its value at the pixel is admissible
    against_name : how to call that image in the output
    subpixel_bits : precision of the implementation under test, for the bounds (default 8)
    """
    return explain_pixels(scene, [(x, y)], against, against_name, subpixel_bits)[0]


def explain_pixels(scene: Scene, pixels, against=None, against_name: str = "image", subpixel_bits: int = 8,
                   tolerance: tol.Tolerance | None = None) -> list:
    """:func:`explain` for several pixels ``[(x, y), ...]`` at once: each draw's geometry and
    the tolerance model's pass are computed once for all of them. ``tolerance``: the
    frame's bounds if already known (a cross-check has them), else they are computed for
    the box around the pixels. Returns one :class:`PixelHistory` per pixel, in order.
    """
    w, h = scene.width, scene.height
    pixels = [(_check_pixel(x, "x", w), _check_pixel(y, "y", h)) for x, y in pixels]
    if not pixels:
        return []
    if against is not None:
        against = _check_image(against, against_name, w, h)
    window = (min(p[0] for p in pixels), max(p[0] for p in pixels), min(p[1] for p in pixels), max(p[1] for p in pixels))
    if tolerance is None:
        tolerance, origin = tol.compute_tolerance(scene, subpixel_bits, window=window), (window[0], window[2])
    elif tolerance.lower.shape[:2] != (h, w) or tolerance.subpixel_bits != subpixel_bits:
        raise ValueError(f"explain: the tolerance given is for {tolerance.lower.shape[1]}x{tolerance.lower.shape[0]} "
                         f"at {tolerance.subpixel_bits} sub-pixel bits, the scene {w}x{h} at {subpixel_bits}")
    else:
        origin = (0, 0)
    offsets = draw_offsets(scene)
    clear = _codes(output.encode(output.clamp01(scene.clear_color), scene.srgb))
    out = [PixelHistory(x, y, w, h, clear) for x, y in pixels]
    # a draw whose bounding box cannot reach the pixels' box needs no geometry (most of the
    # roll's 400, for one pixel); a pixel more than the box covers rounding
    near = tol.draws_near_window(scene, window, setup.ONE)
    for d in sorted(near):  # one draw's geometry in memory at a time
        at = _DrawAtPixels(scene, d, scene.draws[d], int(offsets[d]))
        for hist in out:
            frags, skipped = at.history(hist.x, hist.y)
            hist.fragments += frags
            hist.skipped += skipped
    candidates = _candidates(scene, subpixel_bits, window, pixels, offsets)
    for hist in out:
        x, y = hist.x, hist.y
        _depth_test(scene, hist.fragments)
        winners = [f for f in hist.fragments if f.depth_test != "failed"]
        hist.final_code = winners[-1].code if winners else hist.clear_code
        hist.final_from = [winners[-1].draw, winners[-1].triangle] if winners else None
        j, i = y - origin[1], x - origin[0]
        one = tol.Tolerance(*(a[j:j + 1, i:i + 1] for a in (tolerance.lower, tolerance.upper, tolerance.reason)),
                            subpixel_bits)
        hist.bounds = _bounds(one, candidates.get((x, y), []), clear)
        hist.skipped += _near_misses(hist)
        if against is not None:
            hist.against = _against(hist, one, against, against_name, x, y)
    return out


def _check_pixel(v, name: str, size: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise TypeError(f"explain: {name} = {v!r}: a pixel index is a whole number")
    if not 0 <= v < size:
        raise ValueError(f"explain: {name} = {v!r} is outside the image (0 <= {name} < {size})")
    return int(v)


def _check_image(other, name: str, w: int, h: int) -> np.ndarray:
    other = np.asarray(other)
    if other.dtype != np.uint8 or other.ndim != 3 or other.shape[2] != 3:
        raise ValueError(f"explain: expected an (H, W, 3) uint8 image to check against, got {other.dtype} {other.shape}")
    if other.shape[:2] != (h, w):
        raise ValueError(f"explain: {name} is {other.shape[1]}x{other.shape[0]}, the scene {w}x{h}")
    return other


# ---- the reference, stage by stage, at one pixel ---------------------------------------


def _codes(a) -> list:
    return [int(v) for v in np.asarray(a).ravel()]


def _floats(a) -> list:
    return [float(v) for v in np.asarray(a).ravel()]


def _at_pixel(t: setup.Triangles, x: int, y: int) -> setup.Triangles:
    """The same triangles with their pixel boxes narrowed to the one pixel."""
    box = np.tile(np.array([x, x, y, y], dtype=np.int64), (len(t), 1))
    return setup.Triangles(t.tri, t.seq, t.x, t.y, t.area2, box)


def _covering(t: setup.Triangles, x: int, y: int, width: int) -> raster.Fragments:
    """The pipeline's coverage test of triangles ``t`` at the one centre: all fragments at once."""
    parts = list(raster.rasterize(_at_pixel(t, x, y), width))
    if not parts:
        return raster.Fragments(np.empty(0, np.int64), np.empty(0, np.int64), np.empty((0, 3), np.int64))
    return raster.Fragments(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("tri", "pix", "edge")))


class _DrawAtPixels:
    """One draw after stages 1-3 (:func:`draw_geometry`, once), asked about single pixels."""

    def __init__(self, scene: Scene, d: int, draw, first_seq: int):
        self.scene, self.d, self.draw, self.first_seq = scene, d, draw, first_seq
        self.geom = geom = draw_geometry(scene, draw, first_seq)
        # each triangle's box of snapped corners (fixed point); a triangle with an invalid
        # corner is never drawn: its box starts beyond every centre
        t0, t1, t2 = geom.tri.T
        self.box = []
        for v in (geom.win.x_fix, geom.win.y_fix):
            a, b, c = v[t0], v[t1], v[t2]
            self.box += [np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)]
        valid = geom.win.valid
        valid = valid[t0] & valid[t1] & valid[t2]
        self.box[0] = np.where(valid, self.box[0], np.iinfo(np.int64).max)
        # the whole draw's box: most pixels of a scene of many small draws (the roll) lie
        # outside most draws, and need no look at their triangles
        self.extent = [f(b[valid]) if valid.any() else 0 for f, b in zip((np.min, np.max, np.min, np.max), self.box)]
        # clipping's verdict on the draw's own triangles, for "clipped away"
        all_tri = vertex.assemble_triangles(draw.mesh)
        inside, _ = clip.classify(geom.vs.pos_clip, all_tri, clip.clip_planes(scene.width, scene.height))
        self.cut = np.flatnonzero(~inside)
        self.cut_pos = geom.vs.pos_clip[all_tri[self.cut]].astype(np.float64)  # (C, 3, 4)

    def history(self, x: int, y: int):
        """``(fragments, skipped)`` of this draw at pixel ``(x, y)``."""
        scene, geom = self.scene, self.geom
        cx, cy = x * setup.ONE + setup.HALF, y * setup.ONE + setup.HALF
        ex0, ex1, ey0, ey1 = self.extent
        if not (ex0 <= cx <= ex1 and ey0 <= cy <= ey1):
            return [], self._clipped_away(x, y)
        x0, x1, y0, y1 = self.box
        # the triangles whose pixel box holds the pixel: the only ones that can cover its centre
        rows = np.flatnonzero((x0 <= cx) & (x1 >= cx) & (y0 <= cy) & (y1 >= cy))
        sub_tri = geom.tri[rows]
        # set up with ``seq`` = row number, so that each fragment leads back to its triangle
        drawn = setup.setup_triangles(geom.win, sub_tri, rows, scene.cull_back_faces, scene.width, scene.height)
        out = self._fragments(drawn, _covering(drawn, x, y, scene.width))
        skipped = []
        if scene.cull_back_faces:
            every = setup.setup_triangles(geom.win, sub_tri, rows, False, scene.width, scene.height)
            culled = np.setdiff1d(every.seq[_covering(every, x, y, scene.width).tri], drawn.seq)
            skipped += [Skipped(self.d, int(s) - self.first_seq, "culled",
                                "back face (clockwise in GL's window space) with GL_CULL_FACE on")
                        for s in np.unique(geom.seq[culled])]
        return out, skipped + self._clipped_away(x, y)

    def _fragments(self, drawn: setup.Triangles, frags: raster.Fragments) -> list:
        """:class:`Fragment` records of the covering fragments, shaded as the pipeline shades them."""
        if frags.tri.size == 0:
            return []
        geom = self.geom
        rows = drawn.seq[frags.tri]
        order = np.lexsort((rows, geom.seq[rows]))  # submission order; pieces in the order clipping made them
        frags = raster.Fragments(frags.tri[order], frags.pix[order], frags.edge[order])
        rows = rows[order]
        win = geom.win
        corners = drawn.tri[frags.tri]  # (F, 3) vertex indices
        bary = raster.barycentrics(frags, drawn)
        z_corner = win.z_win[corners]
        z = bary[:, 0] * z_corner[:, 0] + bary[:, 1] * z_corner[:, 1] + bary[:, 2] * z_corner[:, 2]
        d24 = raster.depth24(bary, z_corner)
        v = shade.interpolate(shade.perspective_weights(bary, win.inv_w[corners]), geom.varyings_at(corners))
        shaded = fragment_shader(self.scene, self.draw)(v)
        codes = output.encode(output.clamp01(shaded), self.scene.srgb)
        out = []
        for i, r in enumerate(rows):
            t = frags.tri[i]
            cs = [Corner(int(corners[i, k]), float(drawn.x[t, k]) / setup.ONE, float(drawn.y[t, k]) / setup.ONE,
                         float(z_corner[i, k]), float(bary[i, k])) for k in range(3)]
            seq = int(geom.seq[r])
            out.append(Fragment(self.d, seq - self.first_seq, seq, bool(geom.clipped[r]), cs, float(z[i]),
                                int(d24[i]), _floats(v[i, :3]), _floats(v[i, 3:]), _floats(shaded[i]),
                                _codes(codes[i]), "", None, None))
        return out

    def _clipped_away(self, x: int, y: int) -> list:
        """Triangles clipping dropped or cut whose unclipped surface lies on the pixel's view
        ray outside the near/far range (the ray test is homogeneous: valid for any ``w``)."""
        if self.cut.size == 0:
            return []
        p = self.cut_pos
        # the centre's ray: clip points (xn w, yn w, z, w); GL's window y grows upwards.
        # Barycentrics b of its hit: sum b (x - xn w) = sum b (y - yn w) = 0, sum b = 1
        xn = 2.0 * (x + 0.5) / self.scene.width - 1.0
        yn = 1.0 - 2.0 * (y + 0.5) / self.scene.height
        m = np.stack([p[..., 0] - xn * p[..., 3], p[..., 1] - yn * p[..., 3], np.ones(p.shape[:2])], axis=1)
        scale = np.prod(np.linalg.norm(m, axis=2), axis=1)
        ok = np.abs(np.linalg.det(m)) > 1e-9 * scale  # not seen edge-on
        b = np.zeros((p.shape[0], 3))
        b[ok] = np.linalg.solve(m[ok], np.tile([0.0, 0.0, 1.0], (int(ok.sum()), 1))[..., None])[..., 0]
        zh, wh = (b * p[..., 2]).sum(1), (b * p[..., 3]).sum(1)
        hit = ok & np.all(b >= 0, axis=1) & (wh > 0)
        out = []
        for i in np.flatnonzero(hit & ((zh < -wh) | (zh > wh))):
            where = "in front of the near plane" if zh[i] < -wh[i] else "beyond the far plane"
            out.append(Skipped(self.d, int(self.cut[i]), "clipped away",
                               f"its surface on this pixel's ray is {where} (z_ndc {zh[i] / wh[i]:.4f})"))
        return out


def _depth_test(scene: Scene, fragments: list) -> None:
    """Run the pipeline's depth test on a one-pixel buffer, fragment by fragment, in order."""
    buffer = depth.clear_keys(1, scene.depth_test)
    held = None
    at = np.zeros(1, dtype=np.int64)
    for f in fragments:
        key = depth.fragment_keys(np.array([f.depth24]), np.array([f.seq]), scene.depth_test)
        f.held = held
        if scene.depth_test:
            f.held_depth24 = int(buffer[0] >> np.uint64(depth.SEQ_BITS))
        if depth.depth_test(buffer, at, key)[0]:
            f.depth_test, held = ("passed" if scene.depth_test else "off"), [f.draw, f.triangle]
        else:
            f.depth_test = "failed"


# ---- bounds and the other image -------------------------------------------------------------


def _candidates(scene: Scene, subpixel_bits: int, window, pixels, offsets) -> dict:
    """``{(x, y): [Candidate]}``: the tolerance model's fragments at the pixels, from one
    pass of its tolerant rasterization over the box around them."""
    wanted = np.array([y * scene.width + x for x, y in pixels], dtype=np.int64)
    out = {}
    for bt in tol._fragments(scene, subpixel_bits, window=window):
        at = np.isin(bt.frags.pix, wanted)
        if not at.any():
            continue
        lo, hi = tol._code_range(scene, bt, at, subpixel_bits)
        idx = np.flatnonzero(at)
        unsnapped = _unsnapped_codes(scene, bt, idx)
        a, b, _ = bt.jitter
        steps = (bt.frags.edge[idx] / np.hypot(a[idx], b[idx])).min(axis=1)
        for k, i in enumerate(idx):
            seq = int(bt.tris.seq[bt.frags.tri[i]])
            d = int(np.searchsorted(offsets, seq, side="right") - 1)
            pix = int(bt.frags.pix[i])
            out.setdefault((pix % scene.width, pix // scene.width), []).append(Candidate(
                d, seq - int(offsets[d]), bool(bt.sure[i]), float(steps[k]), float(bt.z[i] - bt.z_slack[i]),
                float(bt.z[i] + bt.z_slack[i]), _floats(lo[k]), _floats(hi[k]), _floats(unsnapped[k])))
    return out


def _bounds(one: tol.Tolerance, cands: list, clear: list) -> Bounds:
    """The pixel's bounds (``one``: (1, 1) arrays), and the fragments behind them, named."""
    flags = int(one.reason[0, 0])
    reasons = [name for bit, name in REASONS.items() if flags & bit]
    lower, upper = _codes(one.lower[0, 0]), _codes(one.upper[0, 0])
    notes = _notes(reasons, cands)
    if cands and not any(c.sure for c in cands) and all(lo <= c <= hi for lo, c, hi in zip(lower, clear, upper)):
        notes.append(f"the cleared colour {_vec(clear)} is admitted: no fragment covers the centre "
                     "for every correct implementation")
    return Bounds(lower, upper, one.subpixel_bits, reasons, notes, cands)


def _near_misses(hist: PixelHistory) -> list:
    """The tolerance model's candidates that the reference neither drew nor culled here."""
    seen = {(f.draw, f.triangle) for f in hist.fragments} | {(s.draw, s.triangle) for s in hist.skipped}
    outside = {}
    for c in hist.bounds.candidates:  # pieces of one clipped triangle: the nearest counts
        key = (c.draw, c.triangle)
        if key not in seen:
            outside[key] = max(outside.get(key, -np.inf), c.edge_steps)
    out = []
    for (d, t), inside in sorted(outside.items()):
        miss = max(-inside, 0.0)
        detail = (f"misses the centre by {miss:.2f} sub-pixel steps" if miss > 0 else
                  "the centre lies on its edge, which the tie rule gives to the triangle beside it")
        out.append(Skipped(d, t, "near miss", detail + " (within the snapping margin: the bounds admit it)", miss))
    return out


def _unsnapped_codes(scene: Scene, bt, idx: np.ndarray) -> np.ndarray:
    """``(F, 3) float64`` unrounded codes of a batch's fragments ``idx`` with the attribute
    planes set up on the unsnapped corners (the set-up llvmpipe uses)."""
    corners = bt.tris.tri[bt.frags.tri[idx]]
    win = bt.geom.win
    xw = win.x_win[corners].astype(np.float64)
    yw = scene.height - win.y_win[corners].astype(np.float64)
    pix = bt.frags.pix[idx]
    bary = raster.point_barycentrics(pix % scene.width + 0.5, pix // scene.width + 0.5, xw, yw)
    v = shade.interpolate(shade.perspective_weights(np.nan_to_num(bary), win.inv_w[corners]),
                          bt.geom.varyings_at(corners))
    return output.exact_codes(output.clamp01(fragment_shader(scene, bt.draw)(v)), scene.srgb)


def _notes(reasons: list, cands: list) -> list:
    """One line per reason naming the fragments behind it."""
    def name(c):
        return f"draw {c.draw} triangle {c.triangle}"

    notes = []
    if "edge" in reasons:
        near = [f"{name(c)} ({_side(c.edge_steps)})" for c in cands if not c.sure]
        notes.append("edge: the centre lies within the snapping margin of an edge of " + ", ".join(near))
    if "depth" in reasons:
        sure = [c for c in cands if c.sure]
        front = min((c.depth_hi for c in sure), default=np.inf)
        ties = [f"{name(c)} (depth {c.depth_lo:.7f} .. {c.depth_hi:.7f})" for c in sure if c.depth_lo <= front]
        notes.append("depth: surfaces within the depth resolution of each other: " + ", ".join(ties))
    if "interpolation" in reasons:
        spread = [f"{name(c)} (codes {_range(c.code_lo, c.code_hi)}; on the unsnapped corners "
                  f"{', '.join(f'{v:.1f}' for v in c.code_unsnapped)})"
                  for c in cands if max(h - lo for lo, h in zip(c.code_lo, c.code_hi)) > 0.5]
        notes.append("interpolation: the colour moves with the attribute set-up (snapped or unsnapped corners): "
                     + ", ".join(spread))
    return notes


def _side(steps: float) -> str:
    if steps == 0:
        return "the centre on its edge"
    return f"the centre {'inside' if steps > 0 else 'outside'} by {abs(steps):.2f} steps"


def _against(hist: PixelHistory, one: tol.Tolerance, other: np.ndarray, name: str, x: int, y: int) -> Against:
    """The cross-check's verdict on ``other``'s value at the pixel (``one``: its bounds, (1, 1))."""
    reference = np.array(hist.final_code, dtype=np.uint8)[None, None]
    cls = CLASSES[int(classify(reference, other[y:y + 1, x:x + 1], one)[0, 0])]
    value = _codes(other[y, x])
    ok = bool(one.admits(other[y:y + 1, x:x + 1])[0, 0])
    if cls == "equal":
        why = "the same value as the reference"
    elif cls == "rounding":
        why = "within one code of the reference: rounding"
    elif ok:
        why = f"within the bounds, which {' and '.join(hist.bounds.reasons)} widen (see above)"
    else:
        why = (f"outside the bounds {_vec(hist.bounds.lower)} .. {_vec(hist.bounds.upper)}: "
               "no correct implementation puts this value here")
    return Against(name, value, ok, cls, why)


# ---- text -----------------------------------------------------------------------------------


def _vec(v) -> str:
    return "(" + ", ".join(f"{c:g}" if isinstance(c, int) else f"{c:.4f}" for c in v) + ")"


def _range(lo, hi) -> str:
    return ", ".join(f"{a:.1f}..{b:.1f}" for a, b in zip(lo, hi))


def _text_lines(h: PixelHistory):
    yield f"pixel ({h.x}, {h.y}) of {h.width}x{h.height} (row 0 at the top)"
    yield f"  clear: {_vec(h.clear_code)}"
    if not h.fragments:
        yield "  no triangle covers the pixel centre"
    for f in h.fragments:
        piece = ", a piece left by clipping" if f.piece else ""
        held = "the clear" if f.held is None else f"draw {f.held[0]} triangle {f.held[1]}"
        if f.held == [f.draw, f.triangle]:
            held += " (an earlier piece of it: equal depth, GL_LESS keeps the first)"
        if f.depth_test == "off":
            test = f"no depth test (GL_DEPTH_TEST off): written over {held}"
        else:
            test = f"depth test {f.depth_test} against {held} (buffer {f.held_depth24})"
        yield f"  draw {f.draw} triangle {f.triangle}{piece}: {test}"
        yield "    corners (px, y down): " + "  ".join(f"v{c.vertex} ({c.x:.4f}, {c.y:.4f}) z {c.z:.7f}" for c in f.corners)
        yield "    barycentrics " + _vec([c.bary for c in f.corners]) + f"  depth {f.depth:.7f} = {f.depth24} / 2^24-1"
        yield f"    colour {_vec(f.color)}  normal {_vec(f.normal)}"
        yield f"    shader output {_vec(f.shader_output)} -> {_vec(f.code)}"
    for s in h.skipped:
        yield f"  draw {s.draw} triangle {s.triangle}: {s.why}: {s.detail}"
    source = "the clear" if h.final_from is None else f"draw {h.final_from[0]} triangle {h.final_from[1]}"
    yield f"  final: {_vec(h.final_code)} from {source}"
    b = h.bounds
    if b is not None:
        why = ", ".join(b.reasons) if b.reasons else "exact up to +-1 rounding"
        yield f"  admissible ({b.subpixel_bits} sub-pixel bits): {_vec(b.lower)} .. {_vec(b.upper)}  [{why}]"
        for n in b.notes:
            yield f"    {n}"
    a = h.against
    if a is not None:
        verdict = "admissible" if a.admissible else "NOT admissible"
        yield f"  {a.name}: {_vec(a.value)}: {verdict} ({a.classification}): {a.why}"
