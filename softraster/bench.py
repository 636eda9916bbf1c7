"""Timing softraster's backends against each other (``softraster bench``).

Every measurement is of whole frames after one warm-up frame, reported as the median of the
repeats; nothing here asserts a speed. Per backend:

* ``numpy``, ``numba``: wall time of ``render(scene)``, with a per-stage breakdown from
  :class:`~softraster.pipeline.render.StageTimer` (vertex, clip and setup, raster, shade,
  output). The Numba backend's first call in the process (compilation, or loading the
  kernels from Numba's disk cache) is reported apart: ``first call - warm median``.
* ``gl``: the seed's draw loop on a real OpenGL context (the GL backend's own program,
  state and draw calls), meshes uploaded once. On Mesa's llvmpipe / softpipe the frame time
  is wall time from the clear through ``glFinish`` (their timer queries follow the CPU
  clock, and the first ``GL_TIME_ELAPSED`` is garbage: ``docs/GL-ORACLE.md``); on other
  drivers it is the difference of two ``GL_TIMESTAMP`` queries (``glQueryCounter``) around
  the clear and the draws, as the exercise measures GPU time.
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

    def stage_median(self, stage: str) -> float | None:
        if not self.stages:
            return None
        return statistics.median(s[stage] for s in self.stages)

    @property
    def triangles_per_second(self) -> float:
        return self.triangles / self.median


def scene_triangles(scene: Scene) -> int:
    return sum(d.mesh.triangle_count for d in scene.draws)


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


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
        return f"compiled {misses} kernels"
    if hits and not misses:
        return f"{hits} kernels loaded from Numba's cache"
    return f"compiled {misses} kernels, {hits} loaded from Numba's cache"


def measure_software(backend: str, scene: Scene, repeat: int, m: Measurement) -> Measurement:
    """Time ``render(scene, backend)``: one warm-up frame (timed as the first call), then
    ``repeat`` frames with a stage timer each."""
    from .render import render

    t0 = time.perf_counter()
    render(scene, backend)
    m.first_call = time.perf_counter() - t0
    for _ in range(repeat):
        timer = StageTimer()
        t0 = time.perf_counter()
        render(scene, backend, timer=timer)
        m.frames.append(time.perf_counter() - t0)
        m.stages.append(dict(timer.seconds))
    if backend == "numba":
        m.note = (f"first call {m.first_call:.2f} s, {m.first_call - m.median:.2f} s more than a warm frame "
                  f"({numba_cache_state()})")
    return m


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


def is_software_gl(renderer: str) -> bool:
    r = renderer.lower()
    return "llvmpipe" in r or "softpipe" in r or "swrast" in r


class GLBench:
    """One GL context for a whole bench run, with the renderer's strings."""

    def __init__(self, timing: str = "auto"):
        from .gl_context import create_context

        self.ctx = create_context()
        info = self.ctx.info
        self.renderer = info.get("GL_RENDERER", "?")
        self.version = info.get("GL_VERSION", "?")
        self.vendor = info.get("GL_VENDOR", "?")
        if timing == "auto":
            timing = "wall" if is_software_gl(self.renderer) else "timestamp"
        self.timing = timing

    def release(self):
        self.ctx.release()

    def measure(self, scene: Scene, repeat: int, m: Measurement) -> Measurement:
        from .backends import gl_backend as G

        ctx = self.ctx
        with ctx:
            meshes = {}
            for d in scene.draws:
                if d.mesh not in meshes:
                    meshes[d.mesh] = G.upload_mesh(ctx, d.mesh)
        try:
            frame = G.render(scene, ctx=ctx, gl_meshes=meshes)  # warm-up (and a check that it renders)
            m.first_call = frame.extras.get("draw_seconds")
            with ctx:  # (G.render leaves no context current)
                try:
                    loop = _GLDrawLoop(ctx, scene, meshes)
                except AttributeError as exc:  # the backend's helpers changed: use its own timing
                    loop = None
                    m.note = f"gl_backend's draw_seconds (wall time; no draw loop: {exc})"
                queries = _TimestampQueries() if (self.timing == "timestamp" and loop is not None) else None
                try:
                    for _ in range(repeat):
                        if loop is None:
                            m.frames.append(G.render(scene, ctx=ctx, gl_meshes=meshes).extras["draw_seconds"])
                        else:
                            m.frames.append(loop.frame(queries))
                finally:
                    if queries is not None:
                        queries.release()
                    if loop is not None:
                        loop.release()
        finally:
            with ctx:
                for gm in meshes.values():
                    gm.release()
        if not m.note:
            m.note = ("GL_TIMESTAMP queries around clear + draws" if queries is not None
                      else "wall time, clear + draws + glFinish")
        return m


class _GLDrawLoop:
    """The GL backend's colour pass without the readback: its program, state and draw calls
    into an sRGB8 + 24-bit depth framebuffer, timed frame by frame."""

    def __init__(self, ctx, scene: Scene, meshes: dict):
        from .assets import asset
        from .backends import gl_backend as G
        from .pipeline.render import draw_offsets

        self.G, self.ctx, self.scene = G, ctx, scene
        self.offsets = draw_offsets(scene)
        self.created = []
        self.programs = {}
        for shading in sorted({d.shading for d in scene.draws}):
            self.programs[shading] = G._program(ctx, asset(G.FRAGMENT_SHADERS[shading]).read_text())
            self.created.append(self.programs[shading])
        self.vaos = {}
        for d in scene.draws:
            program = self.programs[d.shading]
            if (id(program), d.mesh) not in self.vaos:
                vao = G._vertex_array(ctx, program, meshes[d.mesh])
                self.created.append(vao)
                self.vaos[(id(program), d.mesh)] = (vao, meshes[d.mesh].element_count)
        size = (scene.width, scene.height)
        self.color = ctx.texture(size, 4, dtype="f1", internal_format=G.GL_SRGB8_ALPHA8)
        self.depth = ctx.depth_renderbuffer(size)
        self.fbo = ctx.framebuffer([self.color], self.depth)
        self.created += [self.color, self.depth, self.fbo]

    def frame(self, queries) -> float:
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

        lines[-1] += f", Numba {numba.__version__} ({numba.get_num_threads()} threads, "
        try:
            lines[-1] += f"threading layer {numba.threading_layer()})"
        except ValueError:
            lines[-1] += "threading layer not started)"
    if gl is not None:
        lines.append(f"- OpenGL: {gl.renderer}; {gl.version}; {gl.vendor}; timing: {gl.timing}")
    elif gl_error:
        lines.append(f"- OpenGL: unavailable ({gl_error})")
    return lines


def _ms(seconds) -> str:
    return "" if seconds is None else f"{seconds * 1e3:,.1f}"


def markdown_table(results: list[Measurement]) -> list[str]:
    header = ["scene", "mode", "backend", "triangles", "frame ms (median)", "Mtri/s"] + [f"{s} ms" for s in STAGES]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    for m in results:
        if m.error:
            row = [m.scene, m.mode, m.backend, f"{m.triangles:,}", f"unavailable ({m.error})", ""] + [""] * len(STAGES)
        else:
            row = [m.scene, m.mode, m.backend, f"{m.triangles:,}", _ms(m.median), f"{m.triangles_per_second / 1e6:,.1f}"]
            row += [_ms(m.stage_median(s)) for s in STAGES]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def ratio_lines(results: list[Measurement]) -> list[str]:
    """Speed ratios from this run: backend against backend (same scene and mode), and
    indexed against soup (same scene and backend)."""
    ok = {(m.scene, m.mode, m.backend): m for m in results if not m.error and m.frames}
    lines = []
    for (scene, mode, backend), m in ok.items():
        gl = ok.get((scene, mode, "gl"))
        if gl is not None and backend != "gl":
            r = gl.median / m.median
            lines.append(f"- {scene} {mode}: {backend} is {r:.2f}x {'faster' if r >= 1 else 'slower'} than gl"
                         + ("" if r >= 1 else f" (gl is {1 / r:.2f}x faster)"))
        if mode == "indexed":
            soup = ok.get((scene, "soup", backend))
            if soup is not None:
                lines.append(f"- {scene} {backend}: indexed is {soup.median / m.median:.2f}x faster than soup")
    for m in results:
        if m.note:
            lines.append(f"- {m.scene} {m.mode} {m.backend}: {m.note}")
    return lines
