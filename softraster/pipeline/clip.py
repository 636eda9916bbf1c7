"""Stage 2: clipping in homogeneous clip space.

A triangle entirely outside one plane is dropped. A triangle crossing the near
(``z < -w``) or far (``z > w``) plane is clipped (Sutherland-Hodgman), its new vertices'
attributes interpolated linearly in clip space. Against x and y there is a **guard band**:
a triangle is only clipped where it reaches :data:`GUARD_BAND_PX` pixels beyond the
viewport, so every triangle a GPU would rasterize unclipped keeps its exact coverage, and the
snapped fixed-point coordinates always fit the integer edge functions.

Every plane is a 4-vector ``p`` with "inside" meaning ``p . (x, y, z, w) >= 0``.
"""

from __future__ import annotations

import numpy as np

F32 = np.float32

#: How far (in pixels) beyond each viewport edge a vertex may lie before x/y clipping.
GUARD_BAND_PX = 16384


#: clipping strategies a correct implementation may use (:func:`clip_planes`)
CLIP_STRATEGIES = ("guard-band", "six-plane", "homogeneous")


def clip_planes(width: int, height: int, strategy: str = "guard-band") -> np.ndarray:
    """``(6, 4) float32`` planes: near, far, then the x/y guard band (left, right, bottom, top).

    ``strategy`` picks another legal implementation's planes: ``"six-plane"`` clips x and y
    at the viewport itself (no guard band); ``"homogeneous"`` stands for a rasterizer that
    clips nothing geometrically and rejects fragments beyond near/far by their depth
    (``to_window(..., clamp_depth=False)``, ``raster.depth24(..., clip_depth=True)``): its
    near/far planes lie at ``z_ndc = -2`` and ``+2``, where every fragment is rejected by
    depth anyway, so they cut nothing that can be seen; they only keep ``w`` away from 0
    (the guard band's four planes all meet at ``x = y = w = 0``).
    """
    if strategy not in CLIP_STRATEGIES:
        raise ValueError(f"clipping strategy must be one of {CLIP_STRATEGIES}, got {strategy!r}")
    band = 0 if strategy == "six-plane" else GUARD_BAND_PX
    gx = F32(1.0 + 2.0 * band / width)  # |x_ndc| <= gx  <=>  window x within the band
    gy = F32(1.0 + 2.0 * band / height)
    planes = np.array(
        [[0, 0, 1, 1], [0, 0, -1, 1], [1, 0, 0, gx], [-1, 0, 0, gx], [0, 1, 0, gy], [0, -1, 0, gy]], dtype=F32
    )
    if strategy == "homogeneous":
        planes[:2, 3] = 2.0  # z >= -2 w, z <= 2 w
    return planes


_NEAR_FAR = np.array([[0, 0, 1, 1], [0, 0, -1, 1]], dtype=F32)


def plane_distances(pos_clip: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """``(..., 4)`` clip positions -> ``(..., P)`` signed distances, float32, fixed order."""
    x, y, z, w = (pos_clip[..., i, None] for i in range(4))
    return ((planes[:, 0] * x + planes[:, 1] * y) + planes[:, 2] * z) + planes[:, 3] * w


def outcodes(pos_clip: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """``(V,) uint8`` per vertex: bit ``p`` set when outside plane ``p``; bit 7 when not finite.

    Outside means ``plane_distances < 0``. For these axis planes the comparison is done
    directly (``z + w < 0`` iff ``z < -w``: a rounded sum keeps the exact sum's sign), which
    gives the same bits without forming the (V, P) distances.
    """
    if not np.array_equal(planes[:2], _NEAR_FAR):  # other planes: test them as they come
        with np.errstate(invalid="ignore"):
            outside = plane_distances(pos_clip, planes) < 0
        finite = np.all(np.isfinite(pos_clip), axis=1)
        weights = (1 << np.arange(planes.shape[0])).astype(np.uint8)
        return (outside.astype(np.uint8) @ weights).astype(np.uint8) | ((~finite).view(np.uint8) << np.uint8(7))
    x, y, z, w = (pos_clip[:, i] for i in range(4))
    gx_w, gy_w = planes[2, 3] * w, planes[4, 3] * w
    code = np.zeros(pos_clip.shape[0], dtype=np.uint8)
    with np.errstate(invalid="ignore"):
        # the common case first: every vertex inside every plane (NaN fails the test; a
        # finite w bounds x, y and z, so they are finite too)
        if np.all((np.abs(z) <= w) & (np.abs(x) <= gx_w) & (np.abs(y) <= gy_w) & np.isfinite(w)):
            return code
        outside = (z < -w, z > w, x < -gx_w, x > gx_w, y < -gy_w, y > gy_w)
    for p, out in enumerate(outside):
        code |= out.view(np.uint8) << np.uint8(p)
    finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(z) & np.isfinite(w)
    code |= (~finite).view(np.uint8) << np.uint8(7)
    return code


def classify(pos_clip: np.ndarray, tri: np.ndarray, planes: np.ndarray):
    """Sort triangles into dropped, drawn as they are, and to be clipped (Cohen-Sutherland).

    Parameters
    ----------
    pos_clip : (V, 4) float32
    tri : (T, 3) int64
    planes : (P, 4) float32, P <= 7

    Returns
    -------
    inside : (T,) bool -- wholly inside every plane: no clipping needed
    crossing : (T,) bool -- straddles at least one plane and is outside none entirely
    Triangles in neither are dropped: all corners outside one plane, or a non-finite
    coordinate (NaN or infinite positions drop their triangle, nothing else).
    """
    code = outcodes(pos_clip, planes)
    if not code.any():  # all inside: nothing to gather
        everything = np.ones(tri.shape[0], dtype=bool)
        return everything, ~everything
    c0, c1, c2 = code[tri[:, 0]], code[tri[:, 1]], code[tri[:, 2]]
    any_out = c0 | c1 | c2
    all_out = c0 & c1 & c2
    inside = any_out == 0
    crossing = (all_out == 0) & (any_out != 0) & (any_out < 128)
    return inside, crossing


def clip_polygons(pos_clip: np.ndarray, varyings: np.ndarray, planes: np.ndarray):
    """Clip triangles against every plane, all triangles at once.

    Parameters
    ----------
    pos_clip : (C, 3, 4) float32 -- corner positions of C triangles
    varyings : (C, 3, K) float32 -- their attributes
    planes : (P, 4) float32

    Returns
    -------
    pos : (C, M, 4) float32, var : (C, M, K) float32, count : (C,) int64
        Each triangle's clipped convex polygon, vertices in the original winding,
        ``count`` of them valid (``M = 3 + P``; each plane adds at most one vertex).
    """
    c, k = pos_clip.shape[0], varyings.shape[2]
    m = 3 + planes.shape[0]
    pos = np.zeros((c, m, 4), F32)
    var = np.zeros((c, m, k), F32)
    pos[:, :3], var[:, :3] = pos_clip, varyings
    count = np.full(c, 3, dtype=np.int64)
    slot = np.arange(m)
    rows = np.arange(c)[:, None]
    for plane in planes:
        pos, var, count = _clip_against(pos, var, count, plane, slot, rows)
    return pos, var, count


def _clip_against(pos, var, count, plane, slot, rows):
    """One Sutherland-Hodgman step of :func:`clip_polygons` (unused slots hold junk: no
    warnings for their NaNs)."""
    c, m = count.shape[0], pos.shape[1]
    k = var.shape[2]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        d = plane_distances(pos, plane[None])[..., 0]  # (C, M)
        valid = slot[None, :] < count[:, None]
        nxt = np.where(slot[None, :] + 1 < count[:, None], slot[None, :] + 1, 0)
        d_nxt = d[rows, nxt]
        cur_in, nxt_in = d >= 0, d_nxt >= 0
        keep = valid & cur_in
        cut = valid & (cur_in != nxt_in)
        # Interpolate from the inside end towards the outside end, whichever edge
        # direction this polygon walks: a neighbour sharing the edge gets the same point.
        a = np.where(cur_in[..., None], pos, pos[rows, nxt])
        b = np.where(cur_in[..., None], pos[rows, nxt], pos)
        va = np.where(cur_in[..., None], var, var[rows, nxt])
        vb = np.where(cur_in[..., None], var[rows, nxt], var)
        da = np.where(cur_in, d, d_nxt)
        db = np.where(cur_in, d_nxt, d)
        t = (da / (da - db))[..., None]
        cut_pos = a + t * (b - a)
        cut_var = va + t * (vb - va)
        # slot 2j: vertex j if inside; slot 2j+1: where edge j leaves or enters
        out_pos = np.stack([pos, cut_pos], axis=2).reshape(c, 2 * m, 4)
        out_var = np.stack([var, cut_var], axis=2).reshape(c, 2 * m, k)
        emit = np.stack([keep, cut], axis=2).reshape(c, 2 * m)
        order = np.argsort(~emit, axis=1, kind="stable")[:, :m]  # emitted slots first, in order
    return out_pos[rows, order], out_var[rows, order], np.minimum(emit.sum(axis=1), m)
    return pos, var, count


def clip_triangles(corner_pos: np.ndarray, corner_var: np.ndarray, planes: np.ndarray):
    """Clip triangles and fan-triangulate the pieces.

    Parameters
    ----------
    corner_pos : (C, 3, 4) float32, corner_var : (C, 3, K) float32 -- the triangles to clip
    planes : (P, 4) float32

    Returns
    -------
    new_pos : (N, 4) float32, new_var : (N, K) float32 -- the pieces' vertices
    new_tri : (F, 3) int64 -- indices into ``new_pos``
    source : (F,) int64 -- which of the C triangles each piece came from
    """
    poly_pos, poly_var, count = clip_polygons(corner_pos, corner_var, planes)
    c, m = count.shape[0], poly_pos.shape[1]
    # fan (0, j, j+1) for j = 1 .. count-2, per polygon
    j = np.arange(1, m - 1)
    fan = j[None, :] < (count[:, None] - 1)  # (C, m-2)
    source, jj = np.nonzero(fan)
    base = source * m
    new_tri = np.stack([base, base + jj + 1, base + jj + 2], axis=1)
    new_pos = poly_pos.reshape(c * m, 4)
    new_var = poly_var.reshape(c * m, -1)
    return new_pos, new_var, new_tri.astype(np.int64), source.astype(np.int64)


#: Relative margin of :func:`bounds_outside_frustum`, in units of the magnitude of the terms
#: summed. float32 rounding in ``vertex.transform_positions`` and in a plane test is below
#: ``8 * 2**-24`` (about 5e-7) of that magnitude; the margin is 20 times more.
BOUNDS_MARGIN = 1e-5


def bounds_outside_frustum(lo: np.ndarray, hi: np.ndarray, proj_camera_world: np.ndarray,
                           planes: np.ndarray):
    """Whether every point of the object-space box ``lo .. hi`` lies outside one plane.

    Parameters
    ----------
    lo, hi : (3,) float -- a mesh's bounding box (``positions.min(axis=0)``, ``.max(axis=0)``)
    proj_camera_world : (4, 4) float32 -- uProjCameraWorld, or (D, 4, 4) for D draws of the mesh
    planes : (P, 4) float32 -- :func:`clip_planes`

    Returns ``True`` (a ``(D,) bool`` array for a stack of matrices) only when
    :func:`classify` would drop every triangle of any mesh inside the box: then the draw can
    be skipped without changing a pixel. A plane's signed distance is linear in the position,
    so its largest value over the box is at one of the 8 corners; they are tested in float64
    with a margin (:data:`BOUNDS_MARGIN`) far above the float32 rounding of the clip
    positions the pipeline computes (so a draw this keeps is always safe to draw, and one
    near the margin draws nothing either way). A non-finite box is never outside.
    """
    m = np.asarray(proj_camera_world, np.float64)
    single = m.ndim == 2
    m = m.reshape(-1, 4, 4)
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        out = np.zeros(m.shape[0], bool)
    else:
        corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        p = planes.astype(np.float64)
        distance = (corners @ m.transpose(0, 2, 1)) @ p.T  # (D, 8, P)
        magnitude = (np.abs(corners) @ np.abs(m).transpose(0, 2, 1)) @ np.abs(p).T  # bound of the terms' sizes
        margin = BOUNDS_MARGIN * magnitude.max(axis=1, keepdims=True) + 1e-30
        out = np.any(np.all(distance < -margin, axis=1), axis=1)
    return bool(out[0]) if single else out
