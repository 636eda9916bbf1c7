"""Stage 3: perspective divide, viewport, sub-pixel snapping, facing, edge functions.

Window coordinates follow GL: ``x_w = (x_ndc + 1) W/2``, ``y_w = (y_ndc + 1) H/2`` (origin at
the lower left), ``z_w = z_ndc/2 + 1/2``. They are snapped to a fixed-point grid of
:data:`SUBPIXEL_BITS` bits (round to nearest, ties to even). From here on the rasterizer
works in **image orientation**, ``y`` growing downwards from row 0 at the top:
``Y_img = H * 2**bits - Y_gl``, an exact integer flip, so the snapped triangle is the one
GL snapped.

Flipping y flips orientation: a triangle that is counter-clockwise in GL's window space
(front facing, ``glFrontFace(GL_CCW)``) is clockwise in image orientation and has a
*negative* doubled area ``(Xb - Xa)(Yc - Ya) - (Yb - Ya)(Xc - Xa)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from typing import Callable

import numpy as np

F32 = np.float32
SUBPIXEL_BITS = 8
ONE = 1 << SUBPIXEL_BITS  # one pixel in fixed point
HALF = ONE >> 1  # a pixel centre is at i * ONE + HALF


#: the fields of :class:`WindowVertices` that :func:`to_window` leaves to be computed when read
DEFERRED_FIELDS = ("x_fix", "y_fix", "z_win", "inv_w")


@dataclass
class WindowVertices:
    """Per-vertex window-space data of one draw.

    x_fix, y_fix : (V,) int64 -- snapped window position, image orientation (y down)
    z_win : (V,) float32 -- window depth in [0, 1]
    inv_w : (V,) float32 -- 1 / w_clip, for perspective-correct interpolation
    valid : (V,) bool -- finite, w > 0, inside the guard band (others are never rasterized)
    x_win, y_win : (V,) float32 -- the unsnapped window position, GL orientation (y up); the
        tolerance model uses it (many GPUs set up attribute planes on unsnapped corners)
    deferred : ``(name, idx) -> values`` -- computes the :data:`DEFERRED_FIELDS` given as
        ``None`` (at vertices ``idx``, or all for ``None``)
    snap_x : ``x_win values -> x_fix values`` -- the snap alone (that of a valid vertex), if known

    From :func:`to_window`, the four :data:`DEFERRED_FIELDS` are computed when first read,
    and :meth:`at` gives one of them at some vertices only. Each is a function of its own
    vertex alone, so the values are the same bits either way; the set-up of a distant mesh
    needs them at a few hundred of its half-million vertices.
    """

    x_fix: np.ndarray | None
    y_fix: np.ndarray | None
    z_win: np.ndarray | None
    inv_w: np.ndarray | None
    valid: np.ndarray
    x_win: np.ndarray
    y_win: np.ndarray
    deferred: Callable | None = field(default=None, repr=False, compare=False)
    snap_x: Callable | None = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        for name in DEFERRED_FIELDS:
            if getattr(self, name) is None:
                delattr(self, name)  # computed when first read, by __getattr__

    def __getattr__(self, name: str):
        # called only for an attribute that is not set: a deferred field not read yet
        if name in DEFERRED_FIELDS and self.__dict__.get("deferred") is not None:
            value = self.deferred(name, None)
            setattr(self, name, value)
            return value
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def at(self, name: str, idx: np.ndarray) -> np.ndarray:
        """Field ``name`` (one of :data:`DEFERRED_FIELDS`) at vertices ``idx`` (int array, any
        shape): gathered from the whole field, or computed at ``idx`` alone when that is
        fewer vertices and the field has not been computed yet."""
        if name in self.__dict__ or idx.size >= self.valid.size:
            return np.take(getattr(self, name), idx)
        return self.deferred(name, idx)


def to_window(pos_clip: np.ndarray, width: int, height: int, guard_px: int, used_inside: bool = False, *,
              subpixel_bits: int = SUBPIXEL_BITS, snap_rounding: str = "half-even", viewport: str = "divide",
              clamp_depth: bool = True) -> WindowVertices:
    """Divide, viewport and snap ``(V, 4) float32`` clip positions.

    ``used_inside``: the caller knows that every vertex a triangle uses lies inside every
    clip plane (as :func:`~softraster.pipeline.clip.classify` found); then ``valid`` only
    needs ``w > 0``, and the coordinates of unused vertices may be junk.

    The keywords choose among legal implementations (:mod:`softraster.variants`; the
    defaults are the reference's): ``subpixel_bits`` (1..8) the snapping grid (kept in
    the reference's 8-bit fixed point, so a coarser grid's points are exact there),
    ``snap_rounding`` ``"half-even"`` or ``"half-up"``, ``viewport`` the float formula
    (:data:`VIEWPORT_FORMULAS`), and ``clamp_depth=False`` keeps window depths outside
    ``[0, 1]`` (a homogeneous rasterizer clips those per fragment).

    The window position and ``valid`` are computed here for every vertex; the snapped
    position, depth and ``1/w`` when they are read (:class:`WindowVertices`).
    """
    _snap(np.zeros(0, F32), bits=subpixel_bits, rounding=snap_rounding)  # bad options fail here, not when read
    x, y, z, w = (pos_clip[:, i] for i in range(4))
    inv_w = z_win = None
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        if viewport == "divide":
            # (x / w + 1) * W/2, in place (the same float32 operations, fewer temporaries)
            x_win = np.divide(x, w)
            x_win += F32(1.0)
            x_win *= F32(width / 2)
            y_win = np.divide(y, w)
            y_win += F32(1.0)
            y_win *= F32(height / 2)
        else:
            inv_w = F32(1.0) / w
            x_win, y_win = (_viewport(c, inv_w, half, viewport) for c, half in ((x, width / 2), (y, height / 2)))
        if used_inside:
            valid = w > 0
            everything = True  # (unused vertices' junk coordinates are never read)
        else:
            # a guard-band vertex is inside the band up to rounding; allow one extra pixel
            z_unclamped = _window_depth(z, w, inv_w, viewport)
            valid = (
                (w > 0)
                & (np.abs(x_win - F32(width / 2)) <= width / 2 + guard_px + 1)
                & (np.abs(y_win - F32(height / 2)) <= height / 2 + guard_px + 1)
                & np.isfinite(z_unclamped)
            )
            everything = bool(valid.all())
            z_win = np.clip(z_unclamped, 0, 1).astype(F32) if clamp_depth else z_unclamped

    def deferred(name: str, idx):
        """Field ``name`` at vertices ``idx`` (``None``: all), by the formulas above."""
        def at(a):
            return a if idx is None else np.take(a, idx)

        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            if name in ("x_fix", "y_fix"):
                c_win = at(x_win if name == "x_fix" else y_win)
                if not everything:  # vertices that are not valid snap as 0 (their values may not fit)
                    c_win = np.where(at(valid), c_win, F32(0))
                c_fix = _snap(c_win, bits=subpixel_bits, rounding=snap_rounding)
                return c_fix if name == "x_fix" else height * ONE - c_fix
            if name == "inv_w":
                return F32(1.0) / at(w)
            depth = _window_depth(at(z), at(w), None if inv_w is None else at(inv_w), viewport)
            return np.clip(depth, 0, 1).astype(F32, copy=False) if clamp_depth else depth

    def snap_x(values: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore"):  # (a NaN's junk belongs to a vertex that is not valid)
            return _snap(values, bits=subpixel_bits, rounding=snap_rounding)

    return WindowVertices(None, None, z_win, inv_w, valid, x_win, y_win, deferred, snap_x)


def _window_depth(z: np.ndarray, w: np.ndarray, inv_w, viewport: str) -> np.ndarray:
    """``(V,) float32`` window depth ``z_ndc / 2 + 1/2``, unclamped (``inv_w``: ``1 / w``, needed
    by the formulas other than ``"divide"``)."""
    if viewport == "divide":
        z_win = np.divide(z, w)
        z_win *= F32(0.5)
        z_win += F32(0.5)
        return z_win
    return _viewport(z, inv_w, 0.5, viewport)


#: ``to_window``'s float formulas for ``(c, 1/w) -> c_win`` (``half`` = W/2, H/2 or 1/2):
#: ``"divide"`` ``(c / w + 1) * half`` (the reference), ``"reciprocal"``
#: ``c * (1/w) * half + half``, ``"fma"`` the same with one rounding for ``* half + half``.
VIEWPORT_FORMULAS = ("divide", "reciprocal", "fma")


def _viewport(c: np.ndarray, inv_w: np.ndarray, half: float, formula: str) -> np.ndarray:
    """``(V,) float32`` window coordinate from clip coordinate ``c`` by a non-reference formula."""
    ndc = c * inv_w
    if formula == "reciprocal":
        return ndc * F32(half) + F32(half)
    if formula == "fma":
        # the product of two float32 is exact in float64; the sum is rounded (to float64,
        # then float32: twice, which may differ from one true rounding only at a tie)
        return (ndc.astype(np.float64) * half + half).astype(F32)
    raise ValueError(f"viewport formula must be one of {VIEWPORT_FORMULAS}, got {formula!r}")


def _snap(v_win: np.ndarray, bits: int = SUBPIXEL_BITS, rounding: str = "half-even") -> np.ndarray:
    """``(V,) float32`` window coordinate -> ``(V,) int64`` fixed point (:data:`ONE` per pixel),
    rounded to the nearest point of a ``bits``-bit grid, ties to even (or ``"half-up"``)."""
    if bits == SUBPIXEL_BITS and rounding == "half-even":
        scaled = np.multiply(v_win, F32(ONE))
        return np.rint(scaled, out=scaled).astype(np.int64)
    if not 1 <= bits <= SUBPIXEL_BITS:
        raise ValueError(f"subpixel_bits must be in 1..{SUBPIXEL_BITS}, got {bits}")
    scaled = v_win.astype(np.float64) * (1 << bits)  # exact: a power of two
    if rounding == "half-even":
        grid = np.rint(scaled)
    elif rounding == "half-up":
        grid = np.floor(scaled + 0.5)
    else:
        raise ValueError(f"snap_rounding must be 'half-even' or 'half-up', got {rounding!r}")
    return grid.astype(np.int64) << (SUBPIXEL_BITS - bits)


@dataclass
class Triangles:
    """Set-up triangles, ready for coverage.

    tri : (T, 3) int64 -- vertex indices, reordered so that the doubled area is positive
                          (clockwise in image orientation)
    seq : (T,) int64 -- submission index (draw order, then triangle order)
    x, y : (T, 3) int64 -- snapped corners, image orientation
    area2 : (T,) int64 -- doubled signed area, > 0
    bbox : (T, 4) int64 -- covered pixel-centre range ``x0, x1, y0, y1`` (inclusive)
    """

    tri: np.ndarray
    seq: np.ndarray
    x: np.ndarray
    y: np.ndarray
    area2: np.ndarray
    bbox: np.ndarray

    def __len__(self):
        return self.tri.shape[0]

    @classmethod
    def concatenate(cls, blocks: list[Triangles]) -> Triangles:
        """The triangles of ``blocks``, in order (``tri``, ``x`` and ``y`` stay transposed views
        of corner-major rows)."""
        if len(blocks) == 1:
            return blocks[0]
        if not blocks:
            empty = np.zeros((3, 0), np.int64)
            return cls(empty.T, empty[0], empty.T, empty.T, empty[0], np.zeros((0, 4), np.int64))
        tri, x, y = (np.concatenate([getattr(b, k).T for b in blocks], axis=1).T for k in ("tri", "x", "y"))
        seq, area2, bbox = (np.concatenate([getattr(b, k) for b in blocks]) for k in ("seq", "area2", "bbox"))
        return cls(tri, seq, x, y, area2, bbox)


def doubled_area(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(T, 3) int64`` corners -> ``(T,) int64`` doubled signed area (image orientation)."""
    return (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (y[:, 1] - y[:, 0]) * (x[:, 2] - x[:, 0])


def centre_range(lo: np.ndarray, hi: np.ndarray, size: int):
    """First and last pixel index whose centre ``i * ONE + HALF`` lies in ``[lo, hi]`` (fixed
    point, int64 arrays), clamped to ``0 .. size-1``; empty where first > last."""
    first = np.maximum(-((HALF - lo) >> SUBPIXEL_BITS), 0)  # ceil((lo - HALF) / ONE); >> floors like //
    last = np.minimum((hi - HALF) >> SUBPIXEL_BITS, size - 1)
    return first, last


def pixel_bbox(x: np.ndarray, y: np.ndarray, width: int, height: int) -> np.ndarray:
    """``(T, 4) int64`` pixel-centre box ``x0, x1, y0, y1`` of ``(T, K) int64`` corners."""
    x0, x1 = centre_range(x.min(axis=1), x.max(axis=1), width)
    y0, y1 = centre_range(y.min(axis=1), y.max(axis=1), height)
    return np.stack([x0, x1, y0, y1], axis=1)


def swap_corners(mask: np.ndarray, *corners: np.ndarray) -> None:
    """Swap corners 1 and 2 of the ``mask``-ed rows of each ``(T, 3)`` array, in place
    (turns a triangle's winding around without moving it)."""
    for a in corners:
        corner1 = a[:, 1].copy()
        np.copyto(a[:, 1], a[:, 2], where=mask)
        np.copyto(a[:, 2], corner1, where=mask)


def select(keep: np.ndarray, *arrays: np.ndarray) -> list[np.ndarray]:
    """``[a[..., keep] for a in arrays]``: the entries of each array (along its last axis)
    where the ``(T,) bool`` mask ``keep`` holds.

    The same elements as boolean indexing, gathered by :func:`np.take` at the mask's
    indices, which is several times faster in NumPy (its boolean and multi-dimensional
    fancy indexing take a slow general path).
    """
    idx = np.flatnonzero(keep)
    return [np.take(a, idx, axis=-1) for a in arrays]


#: Triangles set up at a time once the first box test has narrowed them (as the rasterizer's
#: chunks: a block's arrays stay in the processor's caches and in memory already mapped).
SETUP_BLOCK = 1 << 15


def setup_triangles(win: WindowVertices, tri: np.ndarray, seq: np.ndarray, cull_back_faces: bool,
                    width: int, height: int) -> Triangles:
    """Facing, culling and bounding boxes for ``(T, 3) int64`` triangles.

    Drops triangles with an invalid vertex, those whose bounding box holds no pixel centre
    (most triangles of a distant mesh: rejected first, one axis at a time, before any other
    work), zero area (degenerate after snapping) and back faces when culling. Front faces
    get two corners swapped so that every edge function is positive inside (facing plays no
    further part: the seed's shaders do not read ``gl_FrontFacing``).
    """
    blocks, _ = triangle_blocks(win, tri, seq, cull_back_faces, width, height)
    return Triangles.concatenate([block() for block in blocks])


def triangle_blocks(win: WindowVertices, tri: np.ndarray, seq: np.ndarray, cull_back_faces: bool,
                    width: int, height: int) -> tuple[list[Callable[[], Triangles]], int]:
    """:func:`setup_triangles` in pieces: the box test along x here, on all triangles; then
    one call per block of at most :data:`SETUP_BLOCK` of the triangles it kept, in order,
    each returning those of its block that :func:`setup_triangles` keeps. Each block is a
    function of its own triangles alone, so blocks may be set up on any thread. Returns the
    calls and how many triangles they hold in all."""
    # Corner-major (3, T) arrays: row k holds corner k of every triangle, so that each test
    # reads contiguous rows. Each block gathers its own triangles' entries.
    corner = np.ascontiguousarray(tri.T)
    x0, x1 = centre_range(*_x_fix_range(win, corner), width)
    keep = x0 <= x1
    if not win.valid.all():
        keep &= np.take(win.valid, corner).all(axis=0)
    kept = np.flatnonzero(keep)
    if 3 * kept.size >= win.valid.size:
        win.y_fix  # (more corners than vertices: snap every vertex once, not each block's corners)
    blocks = [partial(_set_up_block, win, kept[lo:lo + SETUP_BLOCK], corner, x0, x1, seq, cull_back_faces, height)
              for lo in range(0, kept.size, SETUP_BLOCK)]
    return blocks, kept.size


def _set_up_block(win: WindowVertices, kept: np.ndarray, corner: np.ndarray, x0: np.ndarray, x1: np.ndarray,
                  seq: np.ndarray, cull_back_faces: bool, height: int) -> Triangles:
    """:func:`setup_triangles` from the box test along y on, for the triangles ``kept``
    (``(K,) int64`` indices into the ``(3, T)`` corners, ``(T,)`` ``x0``, ``x1`` and ``seq``),
    whose ``x0 .. x1`` hold a pixel centre."""
    corner, x0, x1, seq = (np.take(a, kept, axis=-1) for a in (corner, x0, x1, seq))
    y = win.at("y_fix", corner)
    y0, y1 = centre_range(y.min(axis=0), y.max(axis=0), height)
    corner, y, x0, x1, y0, y1, seq = select(y0 <= y1, corner, y, x0, x1, y0, y1, seq)
    x = win.at("x_fix", corner)

    area2 = doubled_area(x.T, y.T)
    front = area2 < 0  # see the module docstring: y points down here
    keep = front if cull_back_faces else area2 != 0
    corner, x, y, x0, x1, y0, y1, seq, area2, front = select(keep, corner, x, y, x0, x1, y0, y1, seq, area2, front)
    tri, x, y = corner.T, x.T, y.T  # (T, 3) views
    swap_corners(front, tri, x, y)  # every edge function is then positive inside
    # the box of the corners is the one found above: swapping corners does not move it
    return Triangles(tri, seq, x, y, np.abs(area2), np.stack([x0, x1, y0, y1], axis=1))


def _x_fix_range(win: WindowVertices, corner: np.ndarray):
    """``(T,) int64`` least and greatest ``x_fix`` of each triangle's corners (``corner``: (3, T)
    vertex indices; junk where a corner is not valid).

    Snapping never reverses the order of two values, so these are the snapped least and
    greatest ``x_win``: where the draw has more vertices than twice its triangles (a soup has
    three for each) and ``x_fix`` has not been computed, two values a triangle are snapped
    rather than every vertex.
    """
    if "x_fix" in win.__dict__ or win.snap_x is None or 2 * corner.shape[1] >= win.valid.size:
        x = win.at("x_fix", corner)
        return x.min(axis=0), x.max(axis=0)
    x_win = np.take(win.x_win, corner)
    return win.snap_x(x_win.min(axis=0)), win.snap_x(x_win.max(axis=0))


def edge_coefficients(t: Triangles, tie_x: str = "left", tie_y: str = "bottom"):
    """Edge functions ``E_i(P) = a_i Px + b_i Py + c_i`` (int64), edge ``i`` opposite corner ``i``.

    ``E_i / area2`` is corner ``i``'s barycentric weight. Returns ``(a, b, c, owns_ties)``,
    each ``(T, 3)`` (a transposed view of ``(3, T)`` edge-major rows); ``owns_ties`` marks
    the edges that own pixel centres lying exactly on them. The rule is llvmpipe's (shown
    against it by ``tests/test_gl_backend.py``): Direct3D's top-left rule applied with GL's
    window ``y`` counted as growing *downwards*, as Mesa's rasterizer counts framebuffer rows. In the picture (row 0 at the top) that
    means: a centre on a vertical or sloped shared edge belongs to the triangle on its
    right (the edge is that triangle's *left* edge), a centre on a horizontal shared edge
    to the triangle *above* it (the edge is that triangle's *bottom* edge).

    Other implementations legally choose otherwise (:mod:`softraster.variants`):
    ``tie_x="right"`` gives ties on sloped and vertical edges to right edges, ``tie_y="top"``
    those on horizontal edges to top edges (both still count rows downwards in the picture).
    """
    if tie_x not in ("left", "right") or tie_y not in ("bottom", "top"):
        raise ValueError(f"tie rule must be left/right and bottom/top edges, got {tie_x!r}, {tie_y!r}")
    # Computed edge-major, on (3, T) rows (each operation then runs along long contiguous
    # rows; NumPy loops over the rows of a (T, 3) array 3 elements at a time), and handed
    # back as (T, 3) views of them. Edge i runs from corner i+1 to corner i+2.
    x, y = np.ascontiguousarray(t.x.T), np.ascontiguousarray(t.y.T)  # (3, T): free where t's are views of such rows
    xs, ys = x[[1, 2, 0]], y[[1, 2, 0]]  # start: corners 1, 2, 0
    dx, dy = x[[2, 0, 1]] - xs, y[[2, 0, 1]] - ys  # end: corners 2, 0, 1
    # E = dx (Py - ys) - dy (Px - xs)
    a, b, c = -dy, dx, dy * xs - dx * ys
    # Positive area in the picture (y down) means clockwise there: a left edge runs up
    # (dy < 0), a bottom edge runs left (dy == 0, dx < 0).
    sloped = (dy < 0) if tie_x == "left" else (dy > 0)
    flat = (dx < 0) if tie_y == "bottom" else (dx > 0)
    owns_ties = sloped | ((dy == 0) & flat)
    return a.T, b.T, c.T, owns_ties.T
