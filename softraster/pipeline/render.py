"""The whole reference pipeline for one ``Scene``: every stage, draw by draw (a large draw
block by block), in order.

Reading this module top to bottom follows a pixel from the scene to the PNG.
"""

from __future__ import annotations

import os
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass, field, replace
from time import perf_counter
from typing import Callable, Iterable, Iterator

import numpy as np

from ..frame import Deferred, Frame
from ..mesh import SimpleMeshData
from ..scene import Draw, Scene
from ..variants import REFERENCE, Variant
from . import clip, depth, output, raster, setup, shade, vertex

F32 = np.float32

#: The stages a :class:`StageTimer` reports, in pipeline order.
STAGES = ("vertex", "clip and setup", "raster", "shade", "output")


class StageTimer:
    """Wall-clock seconds per pipeline stage, summed over a frame's draws (for ``softraster bench``);
    :func:`render_numpy` adds those of its set-up threads too, so the stages may add up to more
    than the frame took.

    ``with timer("raster"): ...`` times a block; ``timer.iterate("raster", gen)`` times the
    work done inside a generator. Render without a timer (the default, :data:`NO_TIMER`) and
    each of these is one call that does nothing.
    """

    def __init__(self):
        self.seconds = dict.fromkeys(STAGES, 0.0)

    def __call__(self, stage: str):
        return _Timed(self.seconds, stage)

    def add(self, other) -> None:
        """Add another timer's seconds to these (a worker thread's; :data:`NO_TIMER` adds none)."""
        for stage, seconds in getattr(other, "seconds", {}).items():
            self.seconds[stage] += seconds

    def iterate(self, stage: str, items: Iterable) -> Iterator:
        it = iter(items)
        while True:
            t0 = perf_counter()
            try:
                item = next(it)
            except StopIteration:
                self.seconds[stage] += perf_counter() - t0
                return
            self.seconds[stage] += perf_counter() - t0
            yield item


class _Timed:
    __slots__ = ("seconds", "stage", "t0")

    def __init__(self, seconds: dict, stage: str):
        self.seconds, self.stage = seconds, stage

    def __enter__(self):
        self.t0 = perf_counter()

    def __exit__(self, *exc):
        self.seconds[self.stage] += perf_counter() - self.t0


class _NoTimer:
    """The timer that is not there: ``with NO_TIMER(stage)`` and ``NO_TIMER.iterate`` cost nothing."""

    _null = nullcontext()

    def __call__(self, stage: str):
        return self._null

    def iterate(self, stage: str, items: Iterable) -> Iterable:
        return items

    def add(self, other) -> None:
        pass


NO_TIMER = _NoTimer()


class FrameBuffers:
    """Colour, depth/ordering key and winning primitive of every pixel, flat ``(H*W, ...)``.

    A pixel some fragment wrote holds a key below the cleared one (a fragment wins only by a
    smaller key), so ``linear`` and ``primitive`` hold values only where ``key`` has changed;
    the clear values of the other pixels are filled in when the frame's ``linear`` and
    ``primitive`` are first read (most callers read only ``color``).
    """

    def __init__(self, scene: Scene, variant: Variant = REFERENCE):
        n = scene.width * scene.height
        self.depth_test, self.variant = scene.depth_test, variant
        self.key = depth.clear_keys(n, scene.depth_test, variant.depth_format)
        self.cleared_key = self.key[:1].copy()
        self.linear = np.empty((n, 3), F32)
        self.primitive = np.empty(n, dtype=np.int64)

    def to_frame(self, scene: Scene, draw_offsets: np.ndarray, renderer: str) -> Frame:
        h, w = scene.height, scene.width
        rounding, depth_format = self.variant.encoder_rounding, self.variant.depth_format
        # the pixels no fragment wrote hold the clear values: encode (and convert) the others
        # (np.take and indices: a boolean mask's slow path avoided)
        written = np.flatnonzero(self.key != self.cleared_key)
        clear_linear = output.clamp01(scene.clear_color)
        color = filled_rows(output.encode(clear_linear, scene.srgb, rounding), h * w)
        write_rows(color, written, output.encode(np.take(self.linear, written, axis=0), scene.srgb, rounding))

        def linear():
            out = filled_rows(clear_linear, h * w)
            write_rows(out, written, np.take(self.linear, written, axis=0))
            return out.reshape(h, w, 3)

        def primitive():
            out = np.full(h * w, -1, np.int64)
            out[written] = np.take(self.primitive, written)
            return out.reshape(h, w)

        def depth_win():
            if not self.depth_test:  # GL does not write depth while the test is off
                return np.ones((h, w), F32)
            cleared = depth.depth_from_keys(self.cleared_key, depth_format)[0]
            out = np.full(h * w, cleared, F32)
            out[written] = depth.depth_from_keys(np.take(self.key, written), depth_format)
            return out.reshape(h, w)

        return Frame(
            color=color.reshape(h, w, 3),
            linear=Deferred(linear),
            depth=Deferred(depth_win),
            primitive=Deferred(primitive),
            draw_offsets=draw_offsets,
            renderer=renderer,
        )


def draw_offsets(scene: Scene) -> np.ndarray:
    """``(D + 1,) int64``: submission index of each draw's first triangle, then the total."""
    counts = [d.mesh.triangle_count for d in scene.draws]
    offsets = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)]).astype(np.int64)
    if offsets[-1] >= depth.SEQ_LIMIT:
        raise ValueError(f"scene has {offsets[-1]:,} triangles; at most {depth.SEQ_LIMIT - 1:,} are supported")
    return offsets


@dataclass
class DrawGeometry:
    """One draw after stages 1-3 (up to window space), before facing and coverage.

    win : window-space vertices: the draw's own ``V``, then those clipping made
    tri : (T, 3) int64 -- triangles to set up, indices into ``win``
    seq : (T,) int64 -- their submission indices (pieces of a clipped triangle share one)
    clipped : (T,) bool -- the triangle is a piece that clipping made
    vertex_varying_rows : (6, N) float32 -- :meth:`varying_rows_at` of every vertex, or ``None``:
        where given, :meth:`corner_varyings` gathers from it (the vertex shader once per vertex),
        else it evaluates the shader once per corner (:func:`set_up_draw` decides which is fewer)
    """

    win: setup.WindowVertices
    tri: np.ndarray
    seq: np.ndarray
    clipped: np.ndarray
    vs: vertex.VertexOut
    clip_varyings: np.ndarray  # (N - V, 6) float32, varyings of the vertices clipping made
    vertex_varying_rows: np.ndarray | None = field(default=None, repr=False)

    @property
    def n_vertices(self) -> int:
        """The draw's own vertices and those clipping made."""
        return self.vs.pos_clip.shape[0] + self.clip_varyings.shape[0]

    def varyings_at(self, idx: np.ndarray) -> np.ndarray:
        """``(..., 6) float32`` v2fColor, v2fNormal of vertices ``idx`` (any int array shape)."""
        rows = self.varying_rows_at(idx.ravel())
        return np.ascontiguousarray(rows.T).reshape(idx.shape + (6,))

    def varying_rows_at(self, idx: np.ndarray) -> np.ndarray:
        """:meth:`varyings_at` varying-major, ``(6, N) float32``, for ``(N,)`` vertices ``idx``."""
        n_own = self.vs.pos_clip.shape[0]
        own = idx < n_own
        if own.all():
            return self.vs.varying_rows(idx)
        out = np.empty((6, idx.size), np.float32)
        out[:, own] = self.vs.varying_rows(idx[own])
        out[:, ~own] = self.clip_varyings[idx[~own] - n_own].T
        return out

    def corner_varyings(self, tri: np.ndarray) -> np.ndarray:
        """``(6, 3, T) float32``: varying k (:meth:`varyings_at`) at corner i of triangle t of
        ``tri`` ((T, 3) int) is ``[k, i, t]``, each a contiguous row over the triangles, as
        the fragment stage gathers them.

        The vertex shader is a pure function of its vertex, so these are the same bits however
        they are evaluated: once per corner, or once per vertex and then gathered, whichever
        is fewer (a distant mesh keeps few of its triangles, a near one shares its vertices;
        :attr:`vertex_varying_rows`).
        """
        corner = tri.T  # (3, T)
        if self.vertex_varying_rows is None:
            return self.varying_rows_at(corner.ravel()).reshape(6, 3, -1)
        return np.take(self.vertex_varying_rows, corner, axis=1)


@dataclass
class MeshOnce:
    """What every draw of one mesh reads alike, made once per frame (the roll draws one mesh
    400 times): :func:`mesh_bounds`, the positions as ``(3, V)`` columns
    (:func:`vertex.position_columns`) and the assembled ``(T, 3) int64`` triangles (read-only:
    the draws share them; stored corner by corner, as the set-up reads them)."""

    bounds: tuple[np.ndarray, np.ndarray] | None
    pos_columns: np.ndarray
    tri: np.ndarray

    @classmethod
    def of(cls, mesh) -> MeshOnce:
        tri = np.ascontiguousarray(vertex.assemble_triangles(mesh).T).T
        tri.flags.writeable = False
        columns = vertex.position_columns(mesh.positions)
        return cls(mesh_bounds(mesh, columns), columns, tri)


def draw_geometry(scene: Scene, draw: Draw, first_seq: int, timer=NO_TIMER, variant: Variant = REFERENCE,
                  mesh_once: MeshOnce | None = None, uniforms=None) -> DrawGeometry:
    """Stages 1-3 of one draw: vertex shader, assembly, clipping, divide/viewport/snap
    (``variant``: another legal implementation's choices, :mod:`softraster.variants`;
    ``mesh_once``: :class:`MeshOnce` of the draw's mesh, ``uniforms``: ``scene.uniforms(draw)``,
    if the caller has them)."""
    width, height = scene.width, scene.height
    proj_camera_world, normal_matrix = scene.uniforms(draw) if uniforms is None else uniforms

    # 1. vertex shader, primitive assembly
    with timer("vertex"):
        columns = None if mesh_once is None else mesh_once.pos_columns
        vs = vertex.run_vertex_stage(draw.mesh, proj_camera_world, normal_matrix, columns)
        all_tri = vertex.assemble_triangles(draw.mesh) if mesh_once is None else mesh_once.tri
        all_seq = first_seq + np.arange(all_tri.shape[0], dtype=np.int64)
    with timer("clip and setup"):
        return _clip_and_window(vs, all_tri, all_seq, width, height, variant)


def _clip_and_window(vs: vertex.VertexOut, all_tri: np.ndarray, all_seq: np.ndarray, width: int,
                     height: int, variant: Variant = REFERENCE) -> DrawGeometry:
    # 2. clipping: most triangles pass untouched; crossing ones become new vertices
    planes = clip.clip_planes(width, height, variant.clipping)
    inside, crossing = clip.classify(vs.pos_clip, all_tri, planes)
    pos_clip = vs.pos_clip
    tri, seq = (all_tri, all_seq) if inside.all() else (all_tri[inside], all_seq[inside])
    clipped = np.zeros(tri.shape[0], dtype=bool)
    clip_varyings = np.empty((0, 6), np.float32)
    if np.any(crossing):
        cross_tri = all_tri[crossing]
        new_pos, clip_varyings, new_tri, source = clip.clip_triangles(
            pos_clip[cross_tri], vs.varyings(cross_tri.ravel()).reshape(-1, 3, 6), planes)
        tri = np.concatenate([tri, new_tri + pos_clip.shape[0]])
        seq = np.concatenate([seq, all_seq[crossing][source]])
        clipped = np.concatenate([clipped, np.ones(new_tri.shape[0], dtype=bool)])
        pos_clip = np.concatenate([pos_clip, new_pos])

    # 3. divide, viewport, snap
    # without clipping every vertex a triangle uses is inside the clip volume: then only
    # w > 0 is left to check
    win = setup.to_window(pos_clip, width, height, clip.GUARD_BAND_PX, used_inside=not np.any(crossing) and inside.all(),
                          subpixel_bits=variant.subpixel_bits, snap_rounding=variant.snap_rounding,
                          viewport=variant.viewport, clamp_depth=variant.clipping != "homogeneous")
    return DrawGeometry(win, tri, seq, clipped, vs, clip_varyings)


def fragment_shader(scene: Scene, draw: Draw) -> Callable[[np.ndarray], np.ndarray]:
    """The draw's fragment shader as a function of ``(F, 6) float32`` interpolated varyings."""
    renormalize, gamma = draw.renormalize, draw.output_gamma

    def shader(v):
        if draw.shading == "lit":
            out = shade.shade_lit(v[:, :3], v[:, 3:], scene.light, renormalize)
        else:
            out = shade.shade_normals(v[:, 3:], renormalize)
        return out if gamma is None else shade.gamma_encode(out, gamma)

    return shader


def mesh_bounds(mesh, pos_columns=None) -> tuple[np.ndarray, np.ndarray] | None:
    """The object-space bounding box ``(lo, hi)`` of a mesh's positions, ``None`` if it has none
    (``pos_columns``: :func:`vertex.position_columns` of them, if the caller has it)."""
    if mesh.positions.shape[0] == 0:
        return None
    # along contiguous columns: NumPy reduces a (V, 3) array's short rows 20 times slower
    columns = vertex.position_columns(mesh.positions) if pos_columns is None else pos_columns
    return columns.min(axis=1), columns.max(axis=1)


def draw_outside_frustum(scene: Scene, draw: Draw, bounds=False, planes=None, proj_camera_world=None) -> bool:
    """Whether the whole draw lies outside one frustum plane, so that skipping it changes
    no pixel (:func:`clip.bounds_outside_frustum` on the mesh's bounding box; ``bounds`` is
    :func:`mesh_bounds` of the draw's mesh, computed here if not given; ``planes``, clip-space
    planes to test instead of the frustum's, e.g. ``tolerance.window_planes``;
    ``proj_camera_world``: the draw's uProjCameraWorld, if the caller has it)."""
    if bounds is False:
        bounds = mesh_bounds(draw.mesh)
    if bounds is None:
        return True
    if proj_camera_world is None:
        proj_camera_world, _ = scene.uniforms(draw)
    if planes is None:
        planes = clip.clip_planes(scene.width, scene.height)
    return clip.bounds_outside_frustum(*bounds, proj_camera_world, planes)


def draw_bounds(scene: Scene) -> list:
    """:func:`mesh_bounds` of each draw's mesh, each mesh's computed once (the roll draws one
    mesh 400 times)."""
    by_mesh = {}
    for draw in scene.draws:
        if id(draw.mesh) not in by_mesh:
            by_mesh[id(draw.mesh)] = mesh_bounds(draw.mesh)
    return [by_mesh[id(draw.mesh)] for draw in scene.draws]


def set_up_draw(scene: Scene, draw: Draw, first_seq: int, variant: Variant = REFERENCE, timer=NO_TIMER,
                mesh_once: MeshOnce | None = None) -> tuple[DrawGeometry, list[Callable[[], setup.Triangles]]] | None:
    """Stages 1-3 of one draw up to its blocks of triangles to set up (``(geom, blocks)``:
    :func:`setup.triangle_blocks`, each call giving a block's set-up triangles), or ``None``
    when the draw lies outside the frustum (``mesh_once``: :class:`MeshOnce` of its mesh, if
    known)."""
    uniforms = scene.uniforms(draw)  # (once: the frustum test and the vertex shader both read them)
    with timer("clip and setup"):
        if draw_outside_frustum(scene, draw, False if mesh_once is None else mesh_once.bounds,
                                proj_camera_world=uniforms[0]):
            return None
    geom = draw_geometry(scene, draw, first_seq, timer, variant, mesh_once, uniforms)

    # 3. (cont.) facing, culling, bounding boxes: the box test along x here, the rest block by block
    with timer("clip and setup"):
        blocks, n_triangles = setup.triangle_blocks(geom.win, geom.tri, geom.seq, scene.cull_back_faces, scene.width,
                                                    scene.height)
    # The per-vertex values the blocks' corners read, made here once where the blocks have more
    # corners than the draw has vertices (not by whichever block comes first: the blocks are
    # set up on several threads at once)
    if 3 * n_triangles >= geom.win.valid.size:
        with timer("raster"):
            geom.win.z_win  # (WindowVertices' deferred fields: computed when read)
        with timer("shade"):
            geom.win.inv_w
    if geom.n_vertices < 3 * n_triangles:
        with timer("shade"):
            geom.vertex_varying_rows = geom.varying_rows_at(np.arange(geom.n_vertices))
    return geom, blocks


@dataclass
class CornerValues:
    """What fragments read at their set-up triangles' corners, gathered once per triangle,
    corner-major (row i holds corner i of every triangle), to be gathered again per fragment
    by its triangle (:func:`at_fragments`).

    z, inv_w : (3, T) float32 -- window depth and 1/w
    varyings : (6, 3, T) float32 -- :meth:`DrawGeometry.corner_varyings`
    x, y : (3, T) float32 or None -- the unsnapped corners in pixels, image orientation, for a
        variant whose attribute planes start from them (``setup_corners``), else ``None``
    """

    z: np.ndarray
    inv_w: np.ndarray
    varyings: np.ndarray
    x: np.ndarray | None = None
    y: np.ndarray | None = None

    @classmethod
    def of(cls, scene: Scene, geom: DrawGeometry, tris: setup.Triangles, variant: Variant = REFERENCE,
           timer=NO_TIMER) -> CornerValues:
        win, corner = geom.win, tris.tri.T  # (3, T)
        with timer("raster"):
            z = win.at("z_win", corner)
            x = y = None
            if variant.setup_corners != "snapped":
                x, y = np.take(win.x_win, corner), scene.height - np.take(win.y_win, corner)
        with timer("shade"):
            return cls(z, win.at("inv_w", corner), geom.corner_varyings(tris.tri), x, y)


def draw_fragments(scene: Scene, draw: Draw, geom: DrawGeometry, tris: setup.Triangles, c: CornerValues,
                   fb: FrameBuffers, timer=NO_TIMER) -> None:
    """Stages 4-6 of one draw's set-up triangles (a block of :func:`set_up_draw`'s, with their
    :class:`CornerValues` ``c``) into ``fb``."""
    variant = fb.variant
    shader = fragment_shader(scene, draw)
    # A fragment's depth is finite and in [0, 1] but for two variants: a homogeneous rasterizer
    # clips by depth (d24 = -1), and unsnapped set-up corners of a degenerate triangle give NaN.
    clip_depth = variant.clipping == "homogeneous"
    negative_depths = clip_depth or variant.setup_corners != "snapped"

    # 4.-6. coverage and depth, depth test, fragment shading of the survivors, reading the
    # triangles' corner values at each fragment
    dtype = np.float64 if variant.shader_precision == "float64" else F32
    for frags in timer.iterate("raster", raster.rasterize(tris, scene.width, tie_x=variant.tie_x, tie_y=variant.tie_y)):
        with timer("raster"):
            if variant.setup_corners == "snapped":
                bary = raster.barycentrics(frags, tris)
            else:
                bary = raster.barycentrics_at(frags, scene.width, at_fragments(c.x, frags.tri),
                                              at_fragments(c.y, frags.tri))
            d24 = raster.depth24(bary, at_fragments(c.z, frags.tri), variant.depth_format, clip_depth)
            key = depth.fragment_keys(d24, np.take(tris.seq, frags.tri), scene.depth_test, variant.depth_format,
                                      negative_depths)
            won = depth.depth_test(fb.key, frags.pix, key)
            if geom.clipped.any():  # pieces of a clipped triangle share a key
                won = depth.first_of_equals(frags.pix, won)
            won = np.flatnonzero(won)
        if won.size == 0:
            continue
        with timer("shade"):
            tri = frags.tri[won]
            weights = shade.perspective_weights(take_rows(bary, won), at_fragments(c.inv_w, tri), dtype)
            v = shade.interpolate(weights, at_fragments(c.varyings, tri).astype(dtype, copy=False))
            pix = frags.pix[won]
            write_rows(fb.linear, pix, output.clamp01(shader(v)))
            fb.primitive[pix] = np.take(tris.seq, tri)


def at_fragments(corner_rows: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Corner values at fragments: ``(..., 3, T)`` corner-major rows (one contiguous row over
    the triangles per corner and component) at the fragments' triangles ``tri`` ((F,) int)
    -> ``(F, 3, ...)``, a transposed view of gathered rows (so NumPy's loops over the
    fragments run along rows of F, not of 3 or 6)."""
    return np.take(corner_rows, tri, axis=-1).T


def take_rows(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[idx]`` for an ``(N, K)`` array and ``(F,)`` indices, in ``a``'s layout: a transposed
    view of ``(K, N)`` rows (as :class:`raster.Fragments`' edges and the weights made from
    them are) is gathered along those rows, where ``np.take(a, idx, axis=0)`` would first
    copy all of ``a``."""
    if a.ndim == 2 and not a.flags.c_contiguous and a.T.flags.c_contiguous:
        return np.take(a.T, idx, axis=1).T
    return np.take(a, idx, axis=0)


def filled_rows(row: np.ndarray, n: int) -> np.ndarray:
    """``(n, K)`` copies of the ``(K,)`` ``row``, made by copying ever longer runs of rows
    (``np.tile`` writes them element by element, several times slower)."""
    out = np.empty((n, row.size), row.dtype)
    out[:1] = row
    done = 1
    while done < n:
        k = min(done, n - done)
        out[done:done + k] = out[:k]
        done += k
    return out


def write_rows(dest: np.ndarray, idx: np.ndarray, rows: np.ndarray) -> None:
    """``dest[idx] = rows`` for ``(N, K)`` arrays, one column at a time (the same writes:
    NumPy's assignment to fancy-indexed rows takes a slow general path)."""
    for k in range(dest.shape[1]):
        dest[:, k][idx] = rows[:, k]


#: In a scene of fewer draws than set-up threads, a draw of a triangle soup of more triangles
#: than this is set up in pieces of at most this many consecutive triangles
#: (:func:`draw_pieces`), so that the worker threads set up the pieces of one large draw at
#: once (with more draws they are busy with the next draws, and a piece costs a call more).
SOUP_PIECE = 1 << 16


def draw_pieces(scene: Scene, offsets: np.ndarray) -> list[tuple[int, Draw, int]]:
    """``(d, draw, first_seq)`` of each piece of the scene's draws to set up, in submission
    order (``offsets``: :func:`draw_offsets`; ``d``: the index of the draw the piece is of).

    In a scene of fewer draws than :data:`SET_UP_THREADS`, a draw of a soup of more than
    :data:`SOUP_PIECE` triangles comes in pieces of consecutive triangles, each a draw of the
    part of the soup its triangles use: a soup's triangles share no vertex and the vertex
    shader is a function of its vertex, so a piece has the same triangles, vertices, uniforms
    and submission indices as in the whole draw. Any other draw comes whole.
    """
    pieces_of = {}  # id(mesh) -> the meshes of its pieces, made once
    out = []
    for d, draw in enumerate(scene.draws):
        mesh = draw.mesh
        if mesh.is_indexed or mesh.triangle_count <= SOUP_PIECE or len(scene.draws) >= SET_UP_THREADS:
            out.append((d, draw, int(offsets[d])))
            continue
        if id(mesh) not in pieces_of:
            corners = [slice(3 * lo, 3 * (lo + SOUP_PIECE)) for lo in range(0, mesh.triangle_count, SOUP_PIECE)]
            pieces_of[id(mesh)] = [SimpleMeshData(mesh.positions[c], mesh.colors[c], mesh.normals[c]) for c in corners]
        for k, piece in enumerate(pieces_of[id(mesh)]):
            out.append((d, replace(draw, mesh=piece), int(offsets[d]) + k * SOUP_PIECE))
    return out


#: Threads that set up draws ahead of the one being rasterized (:func:`render_numpy`).
SET_UP_THREADS = max(1, min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1, 4))


def _in_order(pool: ThreadPoolExecutor, task: Callable, n: int, ahead: int) -> Iterator:
    """``task(0), task(1), ... task(n - 1)``'s results in order, each run on ``pool`` while
    at most ``ahead`` of them wait to be taken (so that memory stays bounded). The first
    ``ahead`` are submitted here, before the first result is asked for."""
    submitted = min(n, ahead)
    waiting = deque(pool.submit(task, i) for i in range(submitted))

    def results():
        for i in range(submitted, n):
            yield waiting.popleft().result()
            waiting.append(pool.submit(task, i))
        while waiting:
            yield waiting.popleft().result()

    return results()


def render_numpy(scene: Scene, progress=None, timer=None, variant: Variant | None = None, **_options) -> Frame:
    """Render ``scene`` with the reference pipeline; ``progress(i, n)`` is called per draw.

    ``timer``, a :class:`StageTimer`, collects the seconds spent in each stage. ``variant``
    (:class:`~softraster.variants.Variant`) switches the stages to another legal
    implementation's choices.
    """
    timer = NO_TIMER if timer is None else timer
    offsets = draw_offsets(scene)
    variant = REFERENCE if variant is None else variant

    def own_timer():  # a worker thread's, added to ``timer`` by this thread
        return NO_TIMER if timer is NO_TIMER else StageTimer()

    def mesh_once(mesh):  # on a worker thread
        with (mesh_timer := own_timer())("vertex"):
            return MeshOnce.of(mesh), mesh_timer

    def set_up_block(geom, block):  # on a worker thread: one block of a draw's triangles, and their corners
        with (block_timer := own_timer())("clip and setup"):
            tris = block()
        corners = CornerValues.of(scene, geom, tris, variant, block_timer) if len(tris) else None
        return tris, corners, block_timer

    pieces = draw_pieces(scene, offsets)

    def set_up(i: int):  # on a worker thread: stages 1-3 of piece i, its blocks handed on to the pool
        (_, draw, first_seq), draw_timer = pieces[i], own_timer()
        once, _ = meshes[id(draw.mesh)].result()
        geom_blocks = set_up_draw(scene, draw, first_seq, variant, draw_timer, once)
        if geom_blocks is None:
            return None, draw_timer
        geom, blocks = geom_blocks
        return (geom, [pool.submit(set_up_block, geom, block) for block in blocks]), draw_timer

    # Worker threads set up the next draws (or pieces of a draw), and the next blocks of one
    # draw's triangles, while this thread draws the fragments of the current block (NumPy
    # lets go of the GIL inside its loops, so they run at once). The image cannot depend on
    # it: each set-up is a function of its piece or block alone, and fragments reach the frame
    # buffers here, block after block and piece after piece, in submission order.
    with ThreadPoolExecutor(SET_UP_THREADS) as pool:
        meshes = {}  # id(mesh) -> MeshOnce(mesh), made once: the roll draws one mesh 400 times
        for _, draw, _ in pieces:
            if id(draw.mesh) not in meshes:  # (submitted before any set-up that waits for it)
                meshes[id(draw.mesh)] = pool.submit(mesh_once, draw.mesh)
        set_ups = _in_order(pool, set_up, len(pieces), 2 * SET_UP_THREADS)
        fb = FrameBuffers(scene, variant)  # (cleared while the first draws are set up)
        for i, (geom_blocks, draw_timer) in enumerate(set_ups):
            timer.add(draw_timer)
            d, draw, _ = pieces[i]
            for block in [] if geom_blocks is None else geom_blocks[1]:
                tris, corners, block_timer = block.result()
                timer.add(block_timer)
                if len(tris):
                    draw_fragments(scene, draw, geom_blocks[0], tris, corners, fb, timer)
            if progress is not None and (i + 1 == len(pieces) or pieces[i + 1][0] != d):  # (draw d's last piece)
                progress(d + 1, len(scene.draws))
    for once in meshes.values():
        timer.add(once.result()[1])
    with timer("output"):
        return fb.to_frame(scene, offsets, "softraster numpy")
