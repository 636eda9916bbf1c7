"""The Numba backend: the reference pipeline compiled, with bit-identical frames.

``render(scene)`` runs the stages of :func:`softraster.pipeline.render.render_numpy` with the
kernels of :mod:`softraster.backends.numba_kernels` (each the twin of NumPy stage functions,
named in its docstring). Consecutive draws of one mesh (the roll: 400 draws of one
Armadillo) go through the stages together, as a *batch*, so that each stage is one parallel
region for many draws:

1. draws whose mesh's bounding box lies outside one frustum plane are skipped
   (:func:`softraster.pipeline.clip.bounds_outside_frustum`, as the reference does);
2. ``vertex_stage``: once per stored vertex and draw (indexed drawing reuses every
   transformed vertex; a soup transforms every corner): clip position, outcodes, window
   position, snap, and each vertex's first / last pixel centre;
3. ``setup_triangles``: the pixel-centre box first (most triangles of the roll hold no pixel
   centre and cost three 4-byte loads), then classification, facing and culling, and for a
   box of one centre the rasterizer's coverage test of it (most of the roll's kept
   triangles miss theirs: dropped here, they cost the rasterizer nothing). The rare
   triangles that cross the near/far plane (or the guard band) are clipped by the
   reference's own code (:func:`clip.clip_triangles`, :func:`setup.to_window`) and set up
   after their draw's other triangles, as in the reference;
4. ``rasterize``: coverage, depth and the depth test, draw after draw, parallel over
   interleaved bands of pixel rows (a wide box's rows narrowed to their covered columns
   first, exactly);
5. ``shade_pixels``: the fragment shader, once per pixel the batch won (the shader is pure,
   so shading the final winners equals the reference's shading of every winner), and the
   output stage's encoding (the twin of ``output.encode``) of the colour it writes, into
   the colour image: a new array each frame, the encoded clear colour (filled by the first
   batch's threads, each its own rows, before they shade them).

Then the rest of the output stage, on the pixels triangles wrote only (``finish_pixels``):
``Frame.linear``, ``depth`` and ``primitive`` are made when first read
(:class:`~softraster.frame.Deferred`) from copies of those pixels' linear colour and key (its
low bits are the primitive). Stages 4-6 (and for the last batch, that copy) of a group of
bands run one after another on one thread, without waiting for the other groups between
them: a batch is one parallel region. The per-pixel buffers (key, linear colour,
bookkeeping: 36 bytes a pixel) are kept between renders of one
frame size (:class:`_Pixels`): a frame neither clears nor faults in a 1280 x 720 buffer, it
sets back what it touched. Per-vertex scratch buffers are made once per ``render`` call and
reused by every batch: a few bytes per vertex, at most about 130 MiB per batch
(:data:`BATCH_VERTICES`; the raster's inputs twice, see below). Small frames run on one
thread, and so do the raster and shade stages of batches that keep few triangles: a parallel
region costs more than it saves there, and far more when other processes hold the cores.
Those stages of such a batch run on one thread *while the next batch is set up* on the
others (:func:`_next_batch`), so that no core waits for the rasterizer: batch ``k + 1``'s
vertex stage and setup write the other side of the scratch than batch ``k``'s raster reads,
and batch ``k``'s raster ends before batch ``k + 1``'s begins. A batch of many draws is cut
into work items of two draws each (:func:`~.numba_kernels.draw_stages`: both draws' vertex
stage, then their setup in one pass over the shared index buffer).
"""

from __future__ import annotations

import functools
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from time import perf_counter

import numba
import numpy as np

from .. import vmlib
from ..errors import SingularMatrixError
from ..frame import Deferred, Frame
from ..pipeline import clip, depth, output, setup, vertex
from ..pipeline.render import NO_TIMER, StageTimer, draw_offsets, filled_rows, write_rows
from ..scene import Scene
from . import numba_kernels as K

F32 = np.float32
#: Pixel rows per band, as a power of two (at least 2**3: a band of the colour image then starts
#: on a word of 8 pixels, numba_kernels.fill_color); bands are dealt to the threads in turn.
BAND_SHIFT = 3
#: Ranges per thread a parallel region is cut into (:func:`_in_threads`), at most.
BLOCKS_PER_THREAD = 4
#: Vertices / triangles per parallel work item, at least.
MIN_CHUNK = 4096
#: Vertex (and triangle) scratch entries a batch of draws may use: 20 bytes per vertex and
#: 12 per triangle (the raster's inputs twice: :class:`_Scratch`), at most 128 MiB in all.
BATCH_VERTICES = 1 << 22
#: Frames with less work than this (vertices + triangles + pixels / 4) run on one thread:
#: a parallel region costs more than it saves there (and much more when the cores are busy).
SMALL_WORK = 1 << 16
#: Batches that keep fewer triangles than this are rasterized and shaded on one thread, beside
#: the next batch's set-up on the others (the roll's batches); the last batch of a frame, with
#: nothing to run beside it, on every thread.
SMALL_RASTER = 1 << 15
RENDERER = "softraster numba"

_EMPTY_VAR = np.zeros((0, 6), F32)
_EMPTY_DEPTH = np.zeros((0, 2), F32)
_EMPTY_PIECES = np.zeros((0, K.REC_COLUMNS), np.int32)


class _Pixels:
    """Per-pixel buffers of one frame size, kept between renders (a pool of them: clearing
    and faulting in some 40 MiB costs a 1280 x 720 frame more than its triangles do).

    Between renders ``stamp`` is -1 everywhere and nothing else is read: a pixel holds the
    cleared values until a batch wins it (``stamp`` is then that batch), and only the pixels a
    render lists in ``touched`` are set back at its end.
    """

    def __init__(self, n_pixels: int):
        self.n = n_pixels
        self.key = np.empty(n_pixels, np.uint64)  # (its seq bits are the pixel's primitive: depth.seq_from_keys)
        self.linear = np.empty((n_pixels, 3), F32)
        self.stamp = np.full(n_pixels, -1, np.int32)  # last batch that won each pixel
        self.winner = np.empty(n_pixels, np.int32)  # record holding each pixel (where stamp = batch)
        self.won = np.empty(n_pixels, np.int32)  # pixels won by the current batch, per group
        self.touched = np.empty(n_pixels, np.int32)  # pixels won in this frame, per group


#: Free :class:`_Pixels`, at most :data:`POOL_SIZE` (each render takes one, or makes one).
_POOL: list = []
_POOL_LOCK = threading.Lock()
POOL_SIZE = 2


def _take_pixels(n_pixels: int) -> _Pixels:
    with _POOL_LOCK:
        for k, pixels in enumerate(_POOL):
            if pixels.n == n_pixels:
                return _POOL.pop(k)
    return _Pixels(n_pixels)


def _give_back(pixels: _Pixels) -> None:
    with _POOL_LOCK:
        _POOL.insert(0, pixels)
        del _POOL[POOL_SIZE:]


@functools.lru_cache(maxsize=16)
def _group_starts(width: int, height: int, n_groups: int) -> np.ndarray:
    """``(n_groups,) int64``: where each group's pixels start in a per-group list (``won``,
    ``touched``): group ``g`` holds the rows of bands ``g, g + n_groups, ...``. (Made once
    per frame size: the kernels only read it.)"""
    rows_per_group = np.bincount((np.arange(height) >> BAND_SHIFT) % n_groups, minlength=n_groups)
    return np.concatenate([[0], np.cumsum(rows_per_group * width)[:-1]]).astype(np.int64)


class _Frame:
    """The frame's buffers (the reference's ``FrameBuffers``, flat ``(H*W, ...)``, from the
    pool), the backend's per-pixel bookkeeping, and the colour image, a new array each frame:
    the encoded clear colour, into which the shader encodes the pixels it colours.

    The colour image is filled with the clear colour's code by the first batch's threads,
    each its own rows, before they shade them (:meth:`fill_rows`; some 0.1-0.2 ms for 1280
    x 720 on one thread), or by :meth:`to_frame` where no batch was drawn."""

    def __init__(self, scene: Scene, n_groups: int):
        w, h = scene.width, scene.height
        self.pixels = _take_pixels(w * h)
        self.clear_linear, self.clear_words, self.clear_key = _clear_values(scene.clear_color.tobytes(), scene.srgb,
                                                                           scene.depth_test)
        self.won_start = _group_starts(w, h, n_groups)
        self.won_count = np.zeros(n_groups, np.int64)
        self.touched_count = np.zeros(n_groups, np.int64)
        self.won_start_1, self.won_count_1 = np.zeros(1, np.int64), np.zeros(1, np.int64)  # one group: all rows
        self.copies = [None] * n_groups  # (touched, linear, key) of each group's pixels (finish)
        # the image as uint64 words (8 pixels are 3 words, filled with the clear code's)
        self.words = np.empty(-(-3 * w * h // 8), np.uint64)
        self.color = self.words.view(np.uint8)[:3 * w * h].reshape(w * h, 3)
        self.filled = False

    def fill_rows(self, lo_group: int, hi_group: int, n_groups: int, scene: Scene) -> None:
        """Fill the colour image's rows of groups ``lo_group .. hi_group - 1`` of ``n_groups``
        (bands of rows as the raster's) with the clear colour's code."""
        K.fill_color(lo_group, hi_group, n_groups, self.words, *self.clear_words, scene.width, scene.height, BAND_SHIFT)

    def finish(self, lo_group: int, hi_group: int) -> None:
        """The output stage of groups ``lo_group .. hi_group - 1`` of the frame's rows, once
        their last batch is shaded: copies of their touched pixels' linear colour and key
        (:func:`~.numba_kernels.finish_pixels`), kept for :meth:`to_frame` (per group: a
        group's count is known once its rows are rasterized, whatever the others')."""
        pb = self.pixels
        for g in range(lo_group, hi_group):
            start, n = int(self.won_start[g]), int(self.touched_count[g])
            copies = np.empty(n, np.int32), np.empty((n, 3), F32), np.empty(n, np.uint64)
            K.finish_pixels(pb.touched[start:start + n], pb.linear, pb.key, pb.stamp, *copies)
            self.copies[g] = copies

    def to_frame(self, scene: Scene, offsets: np.ndarray) -> Frame:
        """Twin of ``FrameBuffers.to_frame``: the colour image now, the other arrays when first
        read (from :meth:`finish`'s copies). The buffers go back to the pool."""
        h, w = scene.height, scene.width
        if not self.filled:  # (no batch drawn)
            self.fill_rows(0, 1, 1, scene)
        color = self.color
        copies = [group for group in self.copies if group is not None]
        _give_back(self.pixels)
        self.pixels = None
        clear_linear, depth_test = self.clear_linear, scene.depth_test

        def full(dtype, clear, values_of):
            """``(H, W, ...)``: the clear value, and ``values_of(linear, key)`` of each group's copies."""
            clear = np.asarray(clear, dtype)  # (a scalar, or a pixel's channels)
            out = filled_rows(clear.reshape(-1), h * w)
            for touched, linear, key in copies:
                write_rows(out, touched, values_of(linear, key).reshape(-1, out.shape[1]))
            return out.reshape((h, w) + clear.shape)

        if depth_test:
            depth_win = Deferred(lambda: full(F32, 1.0, lambda linear, key: depth.depth_from_keys(key)))
        else:  # GL does not write depth while the test is off
            depth_win = Deferred(lambda: np.ones((h, w), F32))
        return Frame(color=color.reshape(h, w, 3), linear=Deferred(lambda: full(F32, clear_linear, lambda lin, key: lin)),
                     depth=depth_win,
                     primitive=Deferred(lambda: full(np.int64, -1, lambda lin, key: depth.seq_from_keys(key, depth_test))),
                     draw_offsets=offsets, renderer=RENDERER)


@functools.lru_cache(maxsize=64)
def _clear_values(clear_color: bytes, srgb: bool, depth_test: bool) -> tuple:
    """The clear values of a frame whose ``Scene.clear_color`` has these bytes (``(3,)
    float32``): the linear colour (``output.clamp01``, read-only), its code (``output.encode``)
    as the 3 words of 8 pixels, and the key of a cleared pixel (``depth.clear_keys``). (Made
    once: some 60-130 us of NumPy calls a frame.)"""
    clear_linear = output.clamp01(np.frombuffer(clear_color, F32))
    clear_linear.flags.writeable = False
    words = tuple(np.tile(output.encode(clear_linear, srgb), 8).view(np.uint64))
    return clear_linear, words, depth.clear_keys(1, depth_test)[0]


class _Scratch:
    """Per-vertex and per-triangle buffers, grown to the largest batch and reused by every
    batch, and each mesh's positions as three coordinate arrays (the vertex loop vectorises).

    The buffers the raster and shade stages read (``xy``, ``rec``) come in two sides: a batch
    is set up into one (:meth:`flip` to the other first) while the batch before it is still
    rasterized from the other (:func:`_next_batch`; the second side is made only then).

    Kept between renders (:func:`_take_scratch`): what a render learnt of its meshes is
    forgotten (their arrays may change in place), the memory is not (faulting in fresh pages
    cost a figure-3 soup frame some 3 ms)."""

    def __init__(self):
        self._xy = [np.zeros(0, np.int64), np.zeros(0, np.int64)]
        self._rec = [np.zeros(0, np.int32), np.zeros(0, np.int32)]
        self.side = 0
        self.key = np.zeros(0, np.uint32)
        self.crossing = np.zeros(0, np.int32)
        self._meshes = {}  # id(mesh) -> (mesh, (px, py, pz), indices, bounds)
        self._spare = {}  # V -> free (3, V) float32 arrays for meshes' coordinates

    def forget(self):
        """Forget this render's meshes; their coordinate arrays become free for the next (and
        only theirs: spares the last render did not take are let go, so that a run over many
        meshes of many sizes does not keep an array of each)."""
        spare = {}
        for entry in self._meshes.values():
            columns = entry[1]
            spare.setdefault(columns[0].shape[0], []).append(columns[3])
        self._meshes, self._spare = {}, spare

    def flip(self):
        self.side ^= 1

    xy = property(lambda self: self._xy[self.side], lambda self, a: self._xy.__setitem__(self.side, a))
    rec = property(lambda self: self._rec[self.side], lambda self, a: self._rec.__setitem__(self.side, a))

    def reserve(self, n_vertices: int, n_triangles: int):
        if self.xy.shape[0] < n_vertices:
            self.xy = np.zeros(n_vertices, np.int64)
        if self.key.shape[0] < n_vertices:
            self.key = np.zeros(n_vertices, np.uint32)
        if self.rec.shape[0] < n_triangles:
            self.rec = np.zeros(n_triangles, np.int32)
        if self.crossing.shape[0] < n_triangles:
            self.crossing = np.zeros(n_triangles, np.int32)

    def grow_vertices(self, n_vertices: int, keep: int):
        """At least ``n_vertices`` entries in ``xy`` / ``key``, the first ``keep`` kept."""
        if self.xy.shape[0] < n_vertices:
            xy = self.xy
            self.xy = np.zeros(n_vertices, np.int64)
            self.xy[:keep] = xy[:keep]
        if self.key.shape[0] < n_vertices:
            key = self.key
            self.key = np.zeros(n_vertices, np.uint32)
            self.key[:keep] = key[:keep]

    def mesh_data(self, mesh):
        """``((px, py, pz), indices, bounds)``: coordinate arrays, the index buffer (a soup's:
        ``0, 1, 2, ...``, primitive assembly of ``GL_TRIANGLES`` from an array) and the
        ``(lo, hi)`` object-space box (None if the mesh is empty)."""
        entry = self._meshes.get(id(mesh))
        if entry is None or entry[0] is not mesh:
            spare = self._spare.get(mesh.vertex_count)
            pos_columns = spare.pop() if spare else np.empty((3, mesh.vertex_count), F32)
            indices = mesh.indices if mesh.is_indexed else _soup_indices(mesh.vertex_count)
            bounds = None  # render.mesh_bounds (the box only decides which draws to skip)
            if mesh.vertex_count:
                bounds = np.empty(3, F32), np.empty(3, F32)
                K.position_columns(mesh.positions, pos_columns, *bounds)  # each coordinate contiguous
            entry = self._meshes[id(mesh)] = (mesh, (*pos_columns, pos_columns), indices, bounds)
        return entry[1][:3], entry[2], entry[3]


_SCRATCH_POOL: list = []  # free _Scratch, at most POOL_SIZE (as _POOL)


def _take_scratch() -> _Scratch:
    with _POOL_LOCK:
        return _SCRATCH_POOL.pop() if _SCRATCH_POOL else _Scratch()


def _give_back_scratch(scratch: _Scratch) -> None:
    scratch.forget()
    with _POOL_LOCK:
        _SCRATCH_POOL.append(scratch)
        del _SCRATCH_POOL[:-POOL_SIZE]


_SOUP_INDICES = np.zeros(0, np.uint32)


def _soup_indices(n: int) -> np.ndarray:
    """``(n,) uint32`` ``0, 1, 2, ...``: a soup's index buffer, a view of one array grown as
    needed (nothing writes it; not flagged read-only, which Numba would compile the kernels
    for again)."""
    global _SOUP_INDICES
    if _SOUP_INDICES.shape[0] < n:
        _SOUP_INDICES = np.arange(max(n, 2 * _SOUP_INDICES.shape[0]), dtype=np.uint32)
    return _SOUP_INDICES[:n]


class _View:
    """``setup.to_window``'s float32 constants for one framebuffer, as the kernels' ``view``."""

    def __init__(self, width: int, height: int):
        planes = clip.clip_planes(width, height)
        side = max(width, height)
        if side > K.MAX_KEY_SIDE or (side + clip.GUARD_BAND_PX + 2) * setup.ONE > K.MAX_FIXED:
            raise ValueError(f"numba backend: a {width} x {height} frame is too large for the kernels' int32 window "
                             "positions and 16-bit keys")
        lim_x = width / 2 + clip.GUARD_BAND_PX + 1
        lim_y = height / 2 + clip.GUARD_BAND_PX + 1
        if float(F32(lim_x)) != lim_x or float(F32(lim_y)) != lim_y:  # to_window compares in float32
            raise ValueError(f"numba backend: guard-band limits {lim_x}, {lim_y} are not exact in float32")
        # the kernels test the planes as clip.outcodes does: near/far z vs w, x and y vs g * w
        expected = np.array([[0, 0, 1, 1], [0, 0, -1, 1], [1, 0, 0, 0], [-1, 0, 0, 0], [0, 1, 0, 0], [0, -1, 0, 0]], F32)
        if not (np.array_equal(planes[:, :3], expected[:, :3]) and np.array_equal(planes[:2, 3], expected[:2, 3])
                and planes[2, 3] == planes[3, 3] and planes[4, 3] == planes[5, 3]):
            raise ValueError("numba backend: clip.clip_planes is not the near/far/guard-band set the kernels test")
        self.planes = planes
        self.view = np.array([planes[2, 3], planes[4, 3], width / 2, height / 2, lim_x, lim_y], F32)


@functools.lru_cache(maxsize=16)
def _view(width: int, height: int) -> _View:
    """:class:`_View` of one frame size, made once (the kernels only read it)."""
    return _View(width, height)


class _Batch:
    """Consecutive draws of one mesh, run through the stages together (fewer parallel regions
    and kernel calls: the roll is 400 draws of one mesh)."""

    def __init__(self, mesh, columns, indices):
        self.mesh, self.columns, self.indices = mesh, columns, indices
        self.draw_ids, self.first_seq, self.mats, self.normal_mats, self.lit = [], [], [], [], []
        self.set_up = None  # what _set_up leaves for _raster_and_shade
        self.raster_groups = 1  # the threads (bands of rows) _raster_and_shade uses

    def add(self, draw_id, first_seq, proj_camera_world, normal_matrix, lit):
        self.draw_ids.append(draw_id)
        self.first_seq.append(first_seq)
        self.mats.append(proj_camera_world)
        self.normal_mats.append(normal_matrix)
        self.lit.append(lit)

    def __len__(self):
        return len(self.draw_ids)


_EXECUTOR = None
_EXECUTOR_LOCK = threading.Lock()
_CHECKED = set()  # kernels whose cache entry has been looked for in this process


def _cached(kernel) -> bool | None:
    """Whether Numba's disk cache holds ``kernel`` compiled for this machine and this source
    (its index, as Numba reads it before it loads one), None if that cannot be told."""
    try:
        cache = kernel._cache
        wanted = cache._index_key(None, kernel.targetctx.codegen())[1:]  # all but the signature
        return any(key[1:] == wanted for key in cache._cache_file._load_index())
    except Exception:  # (Numba's private cache API changed: say nothing rather than something wrong)
        return None


def _say_if_compiling(kernels) -> None:
    """Before the first call in this process of ``kernels``: if the disk cache lacks any of
    them, say on stderr that they are compiled now, once, and where later runs load them from."""
    todo = [k for k in kernels if k not in _CHECKED and not k.signatures]
    _CHECKED.update(todo)
    missing = [k for k in todo if _cached(k) is False]
    if missing:
        where = missing[0]._cache._cache_path
        print(f"softraster: compiling the Numba backend's kernels ({', '.join(k.__name__ for k in missing)}), once: "
              f"some seconds; later runs load them from the cache in {where}", file=sys.stderr, flush=True)


def thread_count() -> int:
    """Threads a large frame runs on: ``numba.set_num_threads``'s count where the calling
    thread set one (a batch worker does), else ``NUMBA_NUM_THREADS`` (default: the CPUs).
    (Asking Numba before its thread pool exists would start that pool, which the backend does
    not use.)"""
    from numba.np.ufunc import parallel

    if getattr(parallel, "_is_initialized", False):
        return max(1, int(numba.get_num_threads()))
    return max(1, int(numba.config.NUMBA_NUM_THREADS))


def _in_threads(n_threads: int, n_items: int, kernel, *args, alongside=None, blocks=None) -> None:
    """``kernel(lo, hi, *args)`` on ranges of ``range(n_items)``, on up to ``n_threads``
    threads at once: the calling thread and a pool's threads take the next of (at most
    ``BLOCKS_PER_THREAD`` per thread) even ranges until none is left, so that a thread the OS
    has not yet run (the cores busy with other processes) leaves its ranges to the others:
    the calling thread waits for the ranges taken, not for the pool's threads (one that
    starts after every range is taken finds none, and nobody waits for it to be scheduled).
    (The kernels release the GIL and write disjoint outputs.)

    ``alongside()`` (if given) runs once meanwhile, on the first pool thread that starts,
    before it takes ranges; or on the calling thread after its ranges where none has started
    by then (one thread left to this process). It must not touch what the kernel writes.
    ``blocks``: the number of ranges, at most (default ``BLOCKS_PER_THREAD`` per thread; more
    where items are long, so that the threads end together)."""
    n = min(n_threads, n_items + (alongside is not None))
    if n <= 1:
        if alongside is not None:
            alongside()
        kernel(0, n_items, *args)
        return
    global _EXECUTOR
    with _EXECUTOR_LOCK:
        if _EXECUTOR is None or _EXECUTOR._max_workers < n - 1:
            _EXECUTOR = ThreadPoolExecutor(max_workers=n - 1, thread_name_prefix="softraster-numba")
        executor = _EXECUTOR
    n_blocks = min(n_items, BLOCKS_PER_THREAD * n if blocks is None else blocks)
    cuts = [n_items * k // n_blocks for k in range(n_blocks + 1)]
    ranges = iter(range(n_blocks))  # (next() on it is atomic under the GIL)
    unclaimed = threading.Lock()  # taken by the thread that runs alongside()
    left = [n_blocks + (alongside is not None)]  # tasks not yet done
    counting = threading.Lock()
    finished = threading.Event()
    errors = []

    def run(task, *task_args):
        try:
            task(*task_args)
        except BaseException as exc:  # (raised on the calling thread, below)
            errors.append(exc)
        finally:
            with counting:
                left[0] -= 1
                if left[0] == 0:
                    finished.set()

    def work(side=False):
        if side and alongside is not None and unclaimed.acquire(blocking=False):
            run(alongside)
        for k in ranges:
            run(kernel, cuts[k], cuts[k + 1], *args)

    for _ in range(n - 1):
        executor.submit(work, True)
    work()
    work(True)  # (alongside(), if no pool thread has taken it)
    finished.wait()  # for the ranges a pool thread took, not for a thread that starts too late to take any
    if errors:
        raise errors[0]


def _n_chunks(n_items: int, n_work: int) -> int:
    return int(max(1, min(4 * n_work, n_items // MIN_CHUNK)))


def tolerance(scene: Scene, subpixel_bits: int = 8):
    """The bounds of ``scene`` (:class:`~softraster.tolerance.Tolerance`), bit for bit
    :func:`softraster.tolerance.compute_tolerance`'s (:mod:`.numba_tolerance`)."""
    from .numba_tolerance import tolerance as numba_tolerance

    return numba_tolerance(scene, subpixel_bits)


def render(scene: Scene, progress=None, timer=None, **_options) -> Frame:
    """Render ``scene``; the frame is bit-identical to the NumPy reference's.

    ``progress(i, n)`` is called after each draw; ``timer`` (a
    :class:`~softraster.pipeline.render.StageTimer`) collects seconds per stage.
    """
    if not all(d.seed_shader for d in scene.draws):  # a mistake's shader (diagnose): the kernels run the seed's
        from ..pipeline.render import render_numpy

        return render_numpy(scene, progress, timer)
    _say_if_compiling(K.KERNELS)
    timer = NO_TIMER if timer is None else timer
    offsets = draw_offsets(scene)
    work = scene.width * scene.height // 4 + sum(d.mesh.vertex_count + d.mesh.triangle_count for d in scene.draws)
    n_groups = 1 if work < SMALL_WORK else thread_count()
    return _render(scene, progress, timer, offsets, n_groups)


def _render(scene, progress, timer, offsets, n_groups):
    with timer("output"):  # the clear
        fb = _Frame(scene, n_groups)
    scratch = _take_scratch()
    try:
        return _render_with(scene, progress, timer, offsets, n_groups, fb, scratch)
    finally:
        _give_back_scratch(scratch)


def _render_with(scene, progress, timer, offsets, n_groups, fb, scratch):
    view = _view(scene.width, scene.height)
    n_draws = len(scene.draws)
    with timer("clip and setup"):
        uniforms = _draw_uniforms(scene)
        skip = _outside_frustum(scene, uniforms, scratch, view)
    pending, reported = None, 0  # the last batch set up, not yet rasterized
    for batch_id, batch in enumerate(_batches(scene, skip, uniforms, offsets, scratch)):
        done = pending
        _next_batch(scene, batch, batch_id, pending, view, fb, scratch, n_groups, timer)
        pending = batch
        if done is not None:
            reported = _report(progress, reported, done.draw_ids[-1] + 1, n_draws)
    if pending is not None:  # the last batch: no set-up left to run beside its raster, so on every thread
        pending.raster_groups = n_groups
        _raster_and_shade(scene, pending, fb, timer, last=True)
    _report(progress, reported, n_draws, n_draws)
    with timer("output"):
        return fb.to_frame(scene, offsets)


def _batches(scene, skip, uniforms, offsets, scratch):
    """The draws not skipped, as :class:`_Batch` es of consecutive draws of one mesh (at most
    :func:`_batch_limit` draws each), in submission order."""
    batch = None
    for i, draw in enumerate(scene.draws):
        if skip[i]:
            continue
        mesh = draw.mesh
        if batch is not None and (batch.mesh is not mesh or len(batch) >= _batch_limit(mesh)):
            yield batch
            batch = None
        if batch is None:
            columns, indices, _ = scratch.mesh_data(mesh)
            batch = _Batch(mesh, columns, indices)
        proj_camera_world, normal_matrix = uniforms[i]
        batch.add(i, int(offsets[i]), proj_camera_world, normal_matrix, draw.shading == "lit")
    if batch is not None:
        yield batch


def _draw_uniforms(scene) -> list:
    """``scene.uniforms(draw)`` of every draw, the same bits: the projection and camera
    matrices made once (``P @ C @ M`` is ``(P @ C) @ M``), the normal matrices inverted as
    one stack (:func:`_normal_matrices`). (Draw by draw they cost the roll's 400 draws some
    40 ms of Python a frame.)"""
    projection_camera = scene.projection_matrix @ scene.world2camera
    proj_camera_world = [(projection_camera @ draw.model2world).astype(F32) for draw in scene.draws]
    return list(zip(proj_camera_world, _normal_matrices(scene.draws)))


#: The normal matrices of model matrices drawn before, by the model matrix's bytes (a pure
#: function of them: the same bits), read-only; at most ``NORMALS_KEPT``. (A frame's camera
#: moves more often than its objects, and ``vmlib.invert``'s conditioning test costs a small
#: frame some 50-100 us a draw.)
_NORMALS: dict = {}
NORMALS_KEPT = 4096


def _normal_matrices(draws) -> list:
    """``draw.normal_matrix()`` of each draw (``vmlib.normal_matrix`` of ``model2world``, or
    the override), the same bits: those of model matrices not met before inverted as one
    stack (``vmlib.invert_stack``), the others from :data:`_NORMALS`. Where one is singular,
    the draws' own method raises the error it raises."""
    out = [draw.normal_matrix_override for draw in draws]
    todo = {}  # model matrix bytes -> the draws that have it
    for i, m in enumerate(out):
        if m is None:
            key = draws[i].model2world.tobytes()
            out[i] = _NORMALS.get(key)
            if out[i] is None:
                todo.setdefault(key, []).append(i)
    if not todo:
        return out
    first = [ids[0] for ids in todo.values()]
    if len(first) == 1:  # (a stack of one costs twice a single inversion)
        normal = [draws[first[0]].normal_matrix()]
    else:
        try:
            inv = vmlib.invert_stack([draws[i].model2world for i in first])
        except SingularMatrixError:
            for i in first:  # (in draw order)
                draws[i].normal_matrix()  # (raises for the first that fails)
            raise
        normal = np.ascontiguousarray(inv.transpose(0, 2, 1)[:, :3, :3])
    keep = len(todo) <= NORMALS_KEPT  # (a frame of more new matrices than that keeps none of them)
    if keep and len(_NORMALS) + len(todo) > NORMALS_KEPT:
        _NORMALS.clear()
    for (key, ids), m in zip(todo.items(), normal):
        m = np.array(m, F32)
        m.flags.writeable = False
        if keep:
            _NORMALS[key] = m
        for i in ids:
            out[i] = m
    return out


#: Meshes drawn with fewer vertices and triangles than this, all their draws together, are
#: drawn without the bounds test (a draw it would skip draws nothing): the test costs some
#: 30-70 us of NumPy calls a mesh, more than the stages take for such draws.
BOUNDS_TESTED = 1 << 12


def _outside_frustum(scene, uniforms, scratch, view) -> np.ndarray:
    """``(D,) bool``: the draws to skip (empty meshes, and those whose mesh's box lies outside
    one frustum plane: one vectorised test per distinct mesh, of :data:`BOUNDS_TESTED` work
    or more)."""
    skip = np.zeros(len(scene.draws), bool)
    by_mesh = {}
    for i, draw in enumerate(scene.draws):
        by_mesh.setdefault(id(draw.mesh), (draw.mesh, []))[1].append(i)
    for mesh, ids in by_mesh.values():
        _, _, bounds = scratch.mesh_data(mesh)
        if mesh.triangle_count == 0 or bounds is None:
            skip[ids] = True
        elif (mesh.vertex_count + mesh.triangle_count) * len(ids) >= BOUNDS_TESTED:
            mats = np.array([uniforms[i][0] for i in ids])
            skip[ids] = clip.bounds_outside_frustum(*bounds, mats, view.planes)
    return skip


def _report(progress, reported: int, done: int, total: int) -> int:
    if progress is not None:
        for k in range(reported + 1, done + 1):
            progress(k, total)
    return done


def _batch_limit(mesh) -> int:
    """Draws per batch: scratch of about :data:`BATCH_VERTICES` vertices, at most 32 draws."""
    return int(max(1, min(32, BATCH_VERTICES // max(mesh.vertex_count, mesh.triangle_count, 1))))


def _next_batch(scene, batch, batch_id, pending, view, fb, scratch, n_groups, timer):
    """Set ``batch`` up (:func:`_set_up`), and rasterize and shade ``pending``, the batch set up
    before it (None for the first): at the same time where ``pending`` is rasterized on one
    thread of several (its raster and shade run on one thread while the others transform and
    set up this batch, into the other side of the scratch), else first. (The raster of one
    batch still follows that of the batch before it.)"""
    alongside = None
    if pending is not None:
        if n_groups > 1 and pending.raster_groups == 1:
            alongside = lambda: _raster_and_shade(scene, pending, fb, timer)  # noqa: E731
            scratch.flip()  # (else the side pending was set up in is free again: one side is enough)
        else:
            _raster_and_shade(scene, pending, fb, timer)
    _set_up(scene, batch, batch_id, view, scratch, n_groups, timer, alongside)


def _set_up(scene, batch, batch_id, view, scratch, n_groups, timer, alongside=None):
    """Stages 1-3 of ``batch`` (the vertex stage, then the setup of each draw's triangles), and
    the clipping of the few triangles that cross a plane; the results are kept on ``batch``
    for :func:`_raster_and_shade`. ``alongside()`` runs on another thread meanwhile."""
    width, height = scene.width, scene.height
    mesh = batch.mesh
    px, py, pz = batch.columns
    n_vert, n_tri, n_draws = mesh.vertex_count, mesh.triangle_count, len(batch)
    indices = batch.indices
    mats = np.ascontiguousarray(np.array(batch.mats, F32))
    scratch.reserve(n_draws * n_vert, n_draws * n_tri)
    cull = scene.cull_back_faces

    n_pairs = (n_draws + 1) // 2
    uncut = n_draws == 1 and _n_chunks(n_vert, 1) == _n_chunks(n_tri, 1) == 1  # (one range of each stage: one thread either way)
    if n_groups == 1 or n_pairs >= BLOCKS_PER_THREAD * n_groups or uncut:  # a work item per two draws: both stages at once
        rec_count, cross_count = np.zeros((n_draws, 1), np.int64), np.zeros((n_draws, 1), np.int64)
        with timer("vertex"):  # (the setup's time too: one loop per pair does both)
            _in_threads(n_groups, n_pairs, K.draw_stages, indices, n_tri, px, py, pz, mats, view.view, width, height,
                        cull, scratch.xy, scratch.key, scratch.rec, rec_count, scratch.crossing, cross_count,
                        alongside=alongside, blocks=n_pairs)  # (a range per pair: two draws' whole stages each)
    else:  # few draws: each cut into ranges of vertices, then of triangles
        _say_if_compiling(K.SPLIT_KERNELS)
        # 1. vertex shader (positions), outcodes, divide, viewport, snap
        with timer("vertex"):
            per_draw = -(-4 * n_groups // n_draws)  # work items: about 4 per thread in all
            n_chunks = _n_chunks(n_vert, per_draw)
            _in_threads(n_groups, n_draws * n_chunks, K.vertex_stage, px, py, pz, mats, view.view, width, height,
                        n_chunks, scratch.xy, scratch.key, alongside=alongside)
        # 2.-3. pixel-centre boxes, classification, facing, culling
        with timer("clip and setup"):
            n_chunks = _n_chunks(n_tri, per_draw)
            rec_count = np.zeros((n_draws, n_chunks), np.int64)
            cross_count = np.zeros((n_draws, n_chunks), np.int64)
            _in_threads(n_groups, n_draws * n_chunks, K.setup_triangles, indices, n_tri, scratch.xy, scratch.key, px,
                        py, pz, mats, view.view, cull, width, height, n_chunks, scratch.rec, rec_count,
                        scratch.crossing, cross_count)
    # clip the few crossing triangles
    with timer("clip and setup"):
        normal_mats = np.ascontiguousarray(np.array(batch.normal_mats, F32))
        pieces, piece_start = _EMPTY_PIECES, np.zeros(n_draws + 1, np.int64)
        extra_var, extra_depth = _EMPTY_VAR, _EMPTY_DEPTH
        if cross_count.any():
            pieces, piece_start, extra_var, extra_depth = _clip_crossing(scene, batch, mats, normal_mats, view,
                                                                         cross_count, scratch)
    # a few small triangles (the roll: some thousands a batch) are rasterized on one thread
    n_records = int(rec_count.sum()) + pieces.shape[0]
    batch.set_up = (batch_id, mats, normal_mats, scratch.xy, scratch.rec, rec_count, pieces, piece_start, extra_var,
                    extra_depth)
    batch.raster_groups = 1 if n_records < SMALL_RASTER else n_groups


def _raster_and_shade(scene, batch, fb, timer, last=False):
    """Stages 4-6 of ``batch`` (set up by :func:`_set_up`), on ``batch.raster_groups`` threads:
    coverage, depth and the depth test, then the fragment shader on the pixels it won, and
    for the ``last`` batch of the frame the output stage (:meth:`_Frame.finish`). Each thread
    does all of them for a group of rows after another (a group's stages touch its rows
    only): one parallel region, no thread waiting for the others between the stages."""
    batch_id, mats, normal_mats, xy, rec, rec_count, pieces, piece_start, extra_var, extra_depth = batch.set_up
    mesh, indices, n_tri = batch.mesh, batch.indices, batch.mesh.triangle_count
    px, py, pz = batch.columns
    first_seq = np.array(batch.first_seq, np.int64)
    won_start, won_count = (fb.won_start_1, fb.won_count_1) if batch.raster_groups == 1 else (fb.won_start, fb.won_count)
    pb = fb.pixels
    n_raster = won_start.shape[0]
    light = scene.light
    lit = np.array(batch.lit)
    caller = threading.get_ident()
    share = NO_TIMER if timer is NO_TIMER else StageTimer()  # the calling thread's time in each stage
    fill, fb.filled = not fb.filled, True  # (the first batch fills the colour image, each group its rows)

    def groups(lo, hi):
        timed = share if threading.get_ident() == caller else NO_TIMER
        # 4.-5. coverage, depth, depth test
        with timed("raster"):
            K.rasterize(lo, hi, indices, n_tri, xy, rec, rec_count, pieces, piece_start, px, py, pz, mats, extra_depth,
                        first_seq, scene.depth_test, scene.width, scene.height, BAND_SHIFT, batch_id, fb.clear_key,
                        pb.key, pb.winner, pb.stamp, pb.won, won_start, won_count, pb.touched, fb.won_start,
                        fb.touched_count)
        if fill:  # (7., the clear colour image: before the shader encodes its pixels into it)
            with timed("output"):
                fb.fill_rows(lo, hi, n_raster, scene)
        # 6. fragment shader on the pixels this batch won
        with timed("shade"):
            K.shade_pixels(lo, hi, indices, n_tri, xy, rec, pieces, pb.winner, pb.won, won_start, won_count, px, py, pz,
                           mats, extra_depth, scene.width, mesh.colors, mesh.normals, normal_mats, extra_var, lit,
                           light.direction, light.diffuse, light.ambient, pb.linear, bool(scene.srgb),
                           *output.SRGB_BUCKETS, fb.color)
        if last:  # 7. (the encoding is done) the pixels' copies
            with timed("output"):
                fb.finish(lo, hi)

    t0 = perf_counter()
    _in_threads(n_raster, n_raster, groups)
    if share is not NO_TIMER:  # the region's time, in the proportions of the calling thread's stages
        wall, spent = perf_counter() - t0, sum(share.seconds.values())
        for stage in share.seconds:
            share.seconds[stage] *= wall / spent if spent else 0.0
        share.seconds["raster"] += 0.0 if spent else wall  # (the pool's threads took every group)
        timer.add(share)
    batch.set_up = None  # (its scratch side is the next batch's but one)


def _clip_crossing(scene, batch, mats, normal_mats, view, cross_count, scratch):
    """Clip the batch's crossing triangles with the reference's NumPy code and set their pieces
    up (after each draw's other triangles, as in the reference). The new vertices go after the
    batch's in the vertex scratch. Returns ``pieces``, ``piece_start`` and the new vertices'
    varyings ``(N, 6)`` and ``(z_win, inv_w)`` ``(N, 2)``, float32."""
    mesh = batch.mesh
    n_vert, n_tri, n_draws = mesh.vertex_count, mesh.triangle_count, len(batch)
    n_chunks = cross_count.shape[1]
    all_tri = vertex.assemble_triangles(mesh)
    corners_of, tri_of, new_pos, new_var, piece_start = [], [], [], [], [0]
    n_new = 0
    for b in range(n_draws):
        runs = [scratch.crossing[b * n_tri + (c * n_tri) // n_chunks:][:cross_count[b, c]] for c in range(n_chunks)]
        cross = np.concatenate(runs).astype(np.int64)
        if cross.size:
            cross_tri = all_tri[cross]
            # the reference's vertex stage on the corners involved (a pure function of each vertex)
            corners, inverse = np.unique(cross_tri, return_inverse=True)
            corner_pos = vertex.transform_positions(mesh.positions[corners], mats[b])
            corner_var = np.concatenate(
                [mesh.colors[corners], vertex.transform_normals(mesh.normals[corners], normal_mats[b])], axis=1)
            pos, var, tri, source = clip.clip_triangles(corner_pos[inverse].reshape(-1, 3, 4),
                                                        corner_var[inverse].reshape(-1, 3, 6), view.planes)
            corners_of.append(tri + n_new)
            tri_of.append(cross[source])
            new_pos.append(pos)
            new_var.append(var)
            n_new += pos.shape[0]
        piece_start.append(piece_start[-1] + (corners_of[-1].shape[0] if cross.size else 0))
    base = n_draws * n_vert  # the new vertices' place in the scratch
    new_pos = np.concatenate(new_pos) if new_pos else np.zeros((0, 4), F32)
    win = setup.to_window(new_pos, scene.width, scene.height, clip.GUARD_BAND_PX)
    scratch.grow_vertices(base + n_new, base)
    x_fix, y_fix = win.x_fix, win.y_fix
    first_x, last_x = setup.centre_range(x_fix, x_fix, scene.width)
    first_y, last_y = setup.centre_range(y_fix, y_fix, scene.height)
    kx = np.minimum(first_x, scene.width) + np.maximum(last_x, -1) + 1
    ky = np.minimum(first_y, scene.height) + np.maximum(last_y, -1) + 1
    new = slice(base, base + n_new)
    scratch.xy[new] = np.where(win.valid, (y_fix << 32) | (x_fix & 0xFFFFFFFF), K.NOT_OK)
    scratch.key[new] = np.where(win.valid, kx | (ky << 16), K.KEY_ALWAYS).astype(np.uint32)
    # set the pieces up, draw by draw (setup_pieces keeps the kept ones in order, at the front)
    all_corners = np.concatenate(corners_of) + base if corners_of else np.zeros((0, 3), np.int64)
    all_tri_of = np.concatenate(tri_of) if tri_of else np.zeros(0, np.int64)
    kept, kept_start = [], [0]
    _say_if_compiling([K.setup_pieces])
    for b in range(n_draws):
        lo, hi = piece_start[b], piece_start[b + 1]
        part = np.zeros((hi - lo, K.REC_COLUMNS), np.int32)
        part[:, K.REC_TRI], part[:, K.REC_DRAW] = all_tri_of[lo:hi], b
        n_kept = K.setup_pieces(np.ascontiguousarray(all_corners[lo:hi]), scratch.xy, scene.width, scene.height,
                                scene.cull_back_faces, part) if hi > lo else 0
        kept.append(part[:n_kept])
        kept_start.append(kept_start[-1] + n_kept)
    pieces = np.ascontiguousarray(np.concatenate(kept))
    extra_var = np.ascontiguousarray(np.concatenate(new_var) if new_var else _EMPTY_VAR, dtype=F32)
    extra_depth = np.ascontiguousarray(np.stack([win.z_win, win.inv_w], axis=1), dtype=F32)
    return pieces, np.array(kept_start, np.int64), extra_var, extra_depth
