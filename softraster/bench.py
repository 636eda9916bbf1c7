"""Timing softraster's backends against each other (``softraster bench``).

Every measurement is of whole frames, timed to the image in memory, after one warm-up frame
per backend; the backends of one scene take turns frame by frame (interleaved, in an order
that alternates), so that a burst of load on a shared machine falls on all of them; each
row reports the minimum and the median of its warm frames. Nothing here asserts a speed.
Per backend:

* ``numpy``, ``numba``: wall time of ``render(scene)`` and reading ``Frame.color``, with a
  per-stage breakdown from :class:`~softraster.pipeline.render.StageTimer` (vertex, clip and
  setup, raster, shade, output). The Numba backend's first call in the process (compilation,
  or loading the kernels from Numba's disk cache) is reported apart: ``first call - warm
  median``.
* ``gl``: the seed's draw loop on a real OpenGL context (the GL backend's own program,
  state and draw calls), meshes uploaded once: wall time from the clear through the draws,
  ``glFinish`` and the colour readback (``glReadPixels`` into a NumPy image, as the GL
  backend reads it). ``--gl-timing timestamp`` instead reports the GPU's time of the clear
  and the draws (two ``GL_TIMESTAMP`` queries), as the exercise measures a GPU; on Mesa's
  llvmpipe / softpipe those queries follow the CPU clock (``docs/GL-ORACLE.md``).
"""

from __future__ import annotations

import ctypes
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass, field


from .pipeline.render import STAGES, StageTimer
from .scene import Scene
from .wording import plural

BACKEND_NAMES = ("numpy", "numba", "gl")

GL_TIMESTAMP = 0x8E28
GL_QUERY_RESULT = 0x8866


@dataclass
class Measurement:
    """One (scene, mode, backend) combination."""

    scene: str
    mode: str
    backend: str
    triangles: int
    frames: list = field(default_factory=list)  # seconds per warm frame
    stages: list = field(default_factory=list)  # per warm frame: {stage: seconds}
    first_call: float | None = None  # seconds of the first frame in this process
    note: str = ""
    error: str = ""

    @property
    def median(self) -> float:
        return statistics.median(self.frames)

    @property
    def best(self) -> float:
        return min(self.frames)

    def stage_median(self, stage: str) -> float | None:
        if not self.stages:
            return None
        return statistics.median(s[stage] for s in self.stages)

    @property
    def triangles_per_second(self) -> float:
        return self.triangles / self.best


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def measure_interleaved(runners: list, repeat: int, log=None) -> None:
    """Warm every runner up once, then take ``repeat`` frames of each, taking turns: frame
    ``i`` of every runner before frame ``i + 1`` of any, in an order that alternates (so
    that no backend always follows the same one). A runner has ``warm_up()``, ``frame()``,
    ``close()``, its :class:`Measurement` ``m`` and ``may_fail``: if such a runner raises
    (a GL driver error), its measurement gets the error and the others go on without it."""
    active = list(runners)

    def step(r, call):
        try:
            call()
        except Exception as exc:
            if not r.may_fail:
                raise
            r.m.error, r.m.frames = f"{type(exc).__name__}: {exc}".splitlines()[0], []
            _log(f"bench: {r.m.backend}: unavailable ({r.m.error})")
            active.remove(r)

    try:
        for r in list(active):
            step(r, r.warm_up)
        for i in range(repeat):
            for r in (active if i % 2 == 0 else active[::-1]):
                step(r, r.frame)
            if log is not None:
                log(i + 1)
    finally:
        for r in runners:
            r.close()


# ---- numpy and numba ----------------------------------------------------------------------


def numba_cache_state() -> str:
    """How the Numba kernels were obtained in this process: compiled, loaded from the disk
    cache, or both (from the dispatchers' statistics)."""
    from numba.core.registry import CPUDispatcher

    from .backends import numba_kernels

    hits = misses = 0
    for obj in vars(numba_kernels).values():
        if isinstance(obj, CPUDispatcher) and obj.signatures:
            stats = obj.stats
            hits += sum(stats.cache_hits.values())
            misses += sum(stats.cache_misses.values())
    if misses and not hits:
        return f"compiled {plural(misses, 'kernel')}"
    if hits and not misses:
        return f"{plural(hits, 'kernel')} loaded from Numba's cache"
    return f"compiled {plural(misses, 'kernel')}, {hits} loaded from Numba's cache"


class SoftwareRunner:
    """Frames of ``render(scene, backend)`` (``numpy`` or ``numba``), to ``Frame.color``."""

    may_fail = False

    def __init__(self, backend: str, scene: Scene, m: Measurement):
        self.backend, self.scene, self.m = backend, scene, m

    def warm_up(self) -> None:
        from .render import render

        t0 = time.perf_counter()
        render(self.scene, self.backend).color
        self.m.first_call = time.perf_counter() - t0

    def frame(self) -> None:
        from .render import render

        timer = StageTimer()
        t0 = time.perf_counter()
        render(self.scene, self.backend, timer=timer).color
        self.m.frames.append(time.perf_counter() - t0)
        self.m.stages.append(dict(timer.seconds))

    def close(self) -> None:
        m = self.m
        if self.backend == "numba" and m.frames:
            m.note = (f"first call {m.first_call:.2f} s, {m.first_call - m.median:.2f} s more than a warm frame "
                      f"({numba_cache_state()})")


_COMPILE_CHILD = """
import sys, time
t0 = time.perf_counter()
from softraster.backends import numba_backend
from softraster.figures import figure_scene
t1 = time.perf_counter()
scene = figure_scene("fig2-default", width=64, height=48)
numba_backend.render(scene)
t2 = time.perf_counter()
numba_backend.render(scene)
t3 = time.perf_counter()
print(t1 - t0, (t2 - t1) - (t3 - t2))
"""


def numba_compile_seconds() -> tuple[float, float]:
    """``(compile, load)``: seconds the Numba backend's first render (a tiny scene) spends
    beyond a warm one in a fresh process with an empty kernel cache (everything compiled),
    and in another fresh process using that cache (kernels loaded)."""
    import subprocess
    import tempfile

    out = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for _ in range(2):
            run = subprocess.run([sys.executable, "-c", _COMPILE_CHILD], env=env, check=True, capture_output=True,
                                 text=True)
            out.append(float(run.stdout.split()[-1]))
    return out[0], out[1]


# ---- gl -----------------------------------------------------------------------------------


class _TimestampQueries:
    """``glGenQueries`` / ``glQueryCounter(GL_TIMESTAMP)`` / ``glGetQueryObjectui64v`` through
    the EGL loader (moderngl has only ``GL_TIME_ELAPSED`` queries)."""

    def __init__(self):
        egl = ctypes.CDLL("libEGL.so.1")
        egl.eglGetProcAddress.restype = ctypes.c_void_p
        egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]

        def proc(name, *argtypes):
            address = egl.eglGetProcAddress(name.encode())
            if not address:
                raise RuntimeError(f"{name} not available")
            return ctypes.CFUNCTYPE(None, *argtypes)(address)

        self._gen = proc("glGenQueries", ctypes.c_int, ctypes.POINTER(ctypes.c_uint))
        self._counter = proc("glQueryCounter", ctypes.c_uint, ctypes.c_uint)
        self._result = proc("glGetQueryObjectui64v", ctypes.c_uint, ctypes.c_uint, ctypes.POINTER(ctypes.c_uint64))
        self._delete = proc("glDeleteQueries", ctypes.c_int, ctypes.POINTER(ctypes.c_uint))
        ids = (ctypes.c_uint * 2)()
        self._gen(2, ids)
        self.ids = ids

    def stamp(self, which: int) -> None:
        self._counter(self.ids[which], GL_TIMESTAMP)

    def seconds(self) -> float:
        """Blocks until both stamps are available; ``(stamp 1 - stamp 0)`` in seconds."""
        t = [ctypes.c_uint64(), ctypes.c_uint64()]
        for i in (0, 1):
            self._result(self.ids[i], GL_QUERY_RESULT, ctypes.byref(t[i]))
        return (t[1].value - t[0].value) * 1e-9

    def release(self) -> None:
        self._delete(2, self.ids)


class GLBench:
    """One GL context for a whole bench run, with the renderer's strings."""

    def __init__(self, timing: str = "wall"):
        from .gl_context import create_context

        self.ctx = create_context()
        info = self.ctx.info
        self.renderer = info.get("GL_RENDERER", "?")
        self.version = info.get("GL_VERSION", "?")
        self.vendor = info.get("GL_VENDOR", "?")
        self.timing = timing  # "wall": to the image in memory; "timestamp": the GPU's clear + draws

    def release(self):
        self.ctx.release()

    def runner(self, scene: Scene, m: Measurement) -> "GLRunner":
        return GLRunner(self, scene, m)


class GLRunner:
    """Frames of the seed's draw loop on ``gl``'s context, meshes uploaded at the warm-up."""

    may_fail = True

    def __init__(self, gl: GLBench, scene: Scene, m: Measurement):
        self.gl, self.scene, self.m = gl, scene, m
        self.meshes, self.loop, self.queries = {}, None, None

    def warm_up(self) -> None:
        from .backends import gl_backend as G

        ctx, scene = self.gl.ctx, self.scene
        with ctx:
            for d in scene.draws:
                if d.mesh not in self.meshes:
                    self.meshes[d.mesh] = G.upload_mesh(ctx, d.mesh)
            self.loop = _GLDrawLoop(ctx, scene, self.meshes)
            if self.gl.timing == "timestamp":
                self.queries = _TimestampQueries()
            self.m.first_call = self.loop.frame(None)  # (shaders compiled, buffers resident)
            G._check_clear(self.loop.fbo, scene, False)  # the GL backend's check of an sRGB clear
        self.m.note = ("GL_TIMESTAMP queries around clear + draws" if self.queries is not None
                       else "wall time, clear + draws + glFinish + colour readback")

    def frame(self) -> None:
        with self.gl.ctx:
            self.m.frames.append(self.loop.frame(self.queries))

    def close(self) -> None:
        with self.gl.ctx:
            if self.queries is not None:
                self.queries.release()
            if self.loop is not None:
                self.loop.release()
            for gm in self.meshes.values():
                gm.release()


class _GLDrawLoop:
    """The GL backend's colour pass: its program, state and draw calls into an sRGB8 + 24-bit
    depth framebuffer, and the colour readback, timed frame by frame."""

    def __init__(self, ctx, scene: Scene, meshes: dict):
        from .backends import gl_backend as G
        from .pipeline.render import draw_offsets

        self.G, self.ctx, self.scene = G, ctx, scene
        self.offsets = draw_offsets(scene)
        self.created = []  # built as the GL backend builds them
        self.programs = G.draw_programs(ctx, scene, self.created)
        self.vaos = G.draw_vertex_arrays(ctx, scene, self.programs, meshes, self.created)
        self.fbo = G.render_target(ctx, (scene.width, scene.height), False, self.created)

    def frame(self, queries) -> float:
        """Seconds of one frame: wall time from the clear to the colour image in memory, or
        with ``queries`` the GPU's time of the clear and the draws."""
        G, ctx, scene = self.G, self.ctx, self.scene
        self.fbo.use()
        G._set_state(ctx, scene, srgb_encode=scene.srgb)
        ctx.finish()
        t0 = time.perf_counter()
        if queries is not None:
            queries.stamp(0)
        self.fbo.clear(*(float(c) for c in scene.clear_color), 1.0, depth=1.0)
        G._draw_all(scene, self.programs, self.vaos, self.offsets)
        if queries is not None:
            queries.stamp(1)
        ctx.finish()
        self.image = G._read(self.fbo, 3, "f1")  # the image, as the GL backend reads it
        wall = time.perf_counter() - t0
        return queries.seconds() if queries is not None else wall

    def release(self):
        self.ctx.detect_framebuffer(0).use()
        for obj in reversed(self.created):
            obj.release()


# ---- the report ---------------------------------------------------------------------------


def machine_lines(gl: GLBench | None, gl_error: str | None) -> list[str]:
    """Markdown lines describing where the numbers were taken."""
    import numpy

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count()
    lines = [f"- CPU: {cpu}, {os.cpu_count()} logical CPUs ({affinity} usable)",
             f"- Python {platform.python_version()}, NumPy {numpy.__version__}"]
    if "numba" in sys.modules:
        import numba

        from .backends.numba_backend import thread_count

        lines[-1] += f", Numba {numba.__version__} (up to {thread_count()} threads)"
    if gl is not None:
        lines.append(f"- OpenGL: {gl.renderer}; {gl.version}; {gl.vendor}; timing: {gl.timing}")
    elif gl_error:
        lines.append(f"- OpenGL: unavailable ({gl_error})")
    return lines


def _ms(seconds) -> str:
    return "" if seconds is None else f"{seconds * 1e3:,.1f}"


def markdown_table(results: list[Measurement]) -> list[str]:
    header = (["scene", "mode", "backend", "triangles", "frame ms (min)", "frame ms (median)", "Mtri/s (min)"]
              + [f"{s} ms" for s in STAGES])
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    for m in results:
        row = [m.scene, m.mode, m.backend, f"{m.triangles:,}"]
        if m.error:
            row += [f"unavailable ({m.error})", "", ""] + [""] * len(STAGES)
        else:
            row += [_ms(m.best), _ms(m.median), f"{m.triangles_per_second / 1e6:,.1f}"]
            row += [_ms(m.stage_median(s)) for s in STAGES]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def faster(a: str, ta: float, b: str, tb: float) -> str:
    """``"a is 2.5x faster than b"`` or ``"b is 2.5x faster than a"``: the ratio said the way
    round that makes it at least 1 (``ta``, ``tb``: seconds)."""
    if ta <= tb:
        return f"{a} is {tb / ta:.2f}x faster than {b}"
    return f"{b} is {ta / tb:.2f}x faster than {a}"


def ratio_lines(results: list[Measurement]) -> list[str]:
    """Speed ratios from this run, of the minima (the medians' in brackets): each backend
    against the others (same scene and mode), and indexed against soup (same scene and
    backend)."""
    ok = {(m.scene, m.mode, m.backend): m for m in results if not m.error and m.frames}
    lines = []
    for (scene, mode, backend), m in ok.items():
        for (s2, mode2, other), m2 in ok.items():
            if (s2, mode2) == (scene, mode) and BACKEND_NAMES.index(other) > BACKEND_NAMES.index(backend):
                lines.append(f"- {scene} {mode}: {faster(backend, m.best, other, m2.best)} "
                             f"(medians: {faster(backend, m.median, other, m2.median)})")
        if mode == "indexed":
            soup = ok.get((scene, "soup", backend))
            if soup is not None:
                lines.append(f"- {scene} {backend}: {faster('indexed', m.best, 'soup', soup.best)} "
                             f"(medians: {faster('indexed', m.median, 'soup', soup.median)})")
    for m in results:
        if m.note:
            lines.append(f"- {m.scene} {m.mode} {m.backend}: {m.note}")
    return lines
