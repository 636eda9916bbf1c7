"""``softraster bench [SCENE...]``: time the backends on figure scenes, print a Markdown table."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from ..wording import plural
from ._args import positive, side
from ._output import RULE_FILES, check_new_files, exit_status_help


HELP = "time the numpy, numba and gl backends on figure scenes, interleaved; Markdown table"

DESCRIPTION = f"""\
Render each SCENE (default: fig4-roll, the exercise's performance scene) with each backend
and each mode, and print a Markdown table: the minimum and the median frame time of --repeat
warm frames (after one warm-up frame each), triangles per second, and for numpy and numba
the median time per pipeline stage (vertex, clip and setup, raster, shade, output). Then the
speed ratios of this run (backend against backend, indexed against soup: of the minima, the
medians' in brackets), how long the Numba backend's first call took (kernel compilation, or
loading them from Numba's disk cache), and the machine: CPUs, Python / NumPy / Numba
versions, the OpenGL renderer. --compile also measures how long compiling the Numba kernels
takes (two fresh processes, the first with an empty kernel cache).

Every frame is timed to the image in memory: render() and Frame.color for numpy and numba;
for gl (the seed's program on a real OpenGL context) the clear, the draws, glFinish and the
colour readback. The backends of a scene take turns frame by frame (numba, gl, gl, numba,
...), so that load from other processes falls on all of them alike; the minimum is the
figure least disturbed by it. --gl-timing timestamp reports the GPU's own time of the clear
and the draws (GL_TIMESTAMP queries) instead: on a GPU driver, as the exercise measures
it (on llvmpipe those queries follow the CPU clock). Where no GL context can be had the
table says 'gl: unavailable (reason)' and the run goes on.

SCENE is a figure view (fig2-top, fig4-roll, ...; 'softraster scenes' lists them) or a
.toml scene file. --mode soup,indexed draws every mesh as the course loader's triangle
soup (glDrawArrays) and as an indexed mesh (glDrawElements). The default run (the roll,
indexed, numba and gl, 3 frames) takes about half a minute; --backend numpy,numba,gl
--mode soup,indexed adds the NumPy reference (seconds a frame on the roll) and the soup.

Progress goes to stderr, the table to stdout, or with -o FILE.md to that file instead.
Times are wall-clock: other processes on the machine change them; the load average is
reported.

{RULE_FILES}

examples:
  softraster bench
  softraster bench fig4-roll --backend numpy,numba,gl --mode soup,indexed --repeat 5
  softraster bench fig1-top fig2-default fig3-lit-front --backend numpy,numba,gl --repeat 9
  softraster bench fig2-default --backend numpy,numba --width 640 --height 360
  softraster bench fig2-top --backend numba --mode indexed -o bench.md

{exit_status_help(
    ok="measured; the table is printed or written (a backend that is not available is a row saying so)",
    bad_input="unknown scene or backend, invalid scene file, an unwritable -o",
    exists="-o names a file that exists and --force was not given",
)}
"""


def _csv(choices):
    def parse(text: str) -> list[str]:
        items = [t.strip() for t in text.split(",") if t.strip()]
        bad = [t for t in items if t not in choices]
        if bad or not items:
            raise argparse.ArgumentTypeError(f"expected a comma-separated list of {', '.join(choices)}; got {text!r}")
        return list(dict.fromkeys(items))

    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..bench import BACKEND_NAMES
    from ..figures import MODES

    parser.add_argument("scenes", metavar="SCENE", nargs="*", default=["fig4-roll"],
                        help="figure views or .toml scene files (default: fig4-roll)")
    # the singular spellings are render's and crosscheck's option names: one backend is a list of one
    parser.add_argument("--backends", "--backend", dest="backends", type=_csv(BACKEND_NAMES), default=["numba", "gl"],
                        metavar="LIST", help="comma-separated, any of numpy,numba,gl (default: numba,gl)")
    parser.add_argument("--modes", "--mode", dest="modes", type=_csv(MODES), default=["indexed"],
                        metavar="LIST", help="comma-separated, any of soup,indexed (default: indexed)")
    parser.add_argument("--repeat", type=positive, default=3, metavar="N",
                        help="warm frames per backend, after one warm-up frame (default: 3)")
    parser.add_argument("--width", type=side, metavar="W", help="image width (default: the scene's, 1280)")
    parser.add_argument("--height", type=side, metavar="H", help="image height (default: the scene's, 720)")
    parser.add_argument("--gl-timing", choices=["wall", "timestamp"], default="wall",
                        help="wall: clear to the colour image in memory, as the other backends (default); "
                        "timestamp: the GPU's time of the clear and the draws")  # fmt: skip
    parser.add_argument("--compile", action="store_true",
                        help="also measure the Numba kernels' compile time: a small render in a fresh process with "
                        "an empty kernel cache, then in one using that cache")  # fmt: skip
    parser.add_argument("--output", "-o", type=Path, metavar="FILE.md", help="write the report here instead of stdout")
    parser.add_argument("--force", "-f", action="store_true", help="replace the -o file if it exists")


def _scene(name: str, mode: str, args):
    from ..figures import FIGURES, sized_figure

    if name in FIGURES:
        return sized_figure(name, args.width, args.height, mode)
    if name.lower().endswith(".toml") or Path(name).is_file():
        from ..scenefile import load_scene_file

        return load_scene_file(name, width=args.width, height=args.height, mode=mode)
    raise ValueError(f"unknown scene {name!r}: not a figure view or a .toml file ('softraster scenes' lists them)")


def run(args) -> int:
    from .. import bench as B

    if args.output is not None:
        check_new_files([(args.output, "report (-o)")], args.force)  # before minutes of timing
    load_before = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    scenes = {(name, mode): _scene(name, mode, args) for name in args.scenes for mode in args.modes}  # bad names fail early

    gl, gl_error = None, None
    if "gl" in args.backends:
        try:
            import moderngl  # noqa: F401

            gl = B.GLBench(args.gl_timing)
        except Exception as exc:  # no moderngl, no libEGL, no 4.3 context: say so and go on
            gl_error = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}".rstrip(": ")
            print(f"gl: unavailable ({gl_error})", file=sys.stderr)

    results = []
    try:
        for (name, mode), scene in scenes.items():
            n_tri = scene.triangle_count
            runners = []
            for backend in args.backends:
                m = B.Measurement(name, mode, backend, n_tri)
                results.append(m)
                if backend == "gl" and gl is None:
                    m.error = gl_error or "not available"
                elif backend == "gl":
                    runners.append(gl.runner(scene, m))
                else:
                    runners.append(B.SoftwareRunner(backend, scene, m))
            names = ", ".join(r.m.backend for r in runners)
            B._log(f"bench: {name} {mode}: {plural(len(scene.draws), 'draw')}, {plural(n_tri, 'triangle')}; {names}: a warm-up "
                   f"frame each, then {plural(args.repeat, 'frame')} each, taking turns ...")
            t0 = time.perf_counter()
            B.measure_interleaved(runners, args.repeat,
                                  log=lambda i: B._log(f"bench: {name} {mode}: {i} of {args.repeat} "
                                                       f"({time.perf_counter() - t0:.1f} s)"))
            for m in results[-len(args.backends):]:
                if m.frames:
                    B._log(f"bench: {name} {mode} {m.backend}: min {m.best * 1e3:,.1f} ms, "
                           f"median {m.median * 1e3:,.1f} ms")
    finally:
        if gl is not None:
            gl.release()

    compile_line = None
    if args.compile and "numba" in args.backends:
        B._log("bench: numba compile time (two fresh processes) ...")
        compiled, loaded = B.numba_compile_seconds()
        compile_line = (f"- Numba kernels, first render in a fresh process beyond a warm one: {compiled:.1f} s "
                        f"with an empty cache (compiling), {loaded:.2f} s from the cache")
    load_after = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    lines = ["## softraster bench", ""]
    lines += [f"{args.repeat} warm frames per row after one warm-up, the backends of a scene taking turns; "
              f"timed to the image in memory; {', '.join(args.scenes)} at {_size(scenes)}.", ""]
    lines += B.markdown_table(results) + [""] + B.ratio_lines(results) + ([compile_line] if compile_line else []) + [""]
    lines += B.machine_lines(gl, gl_error)
    if load_before is not None:
        lines.append(f"- 1-minute load average: {load_before:.2f} before, {load_after:.2f} after")
    text = "\n".join(lines) + "\n"
    if args.output:
        from ..fileio import write_bytes_atomic

        write_bytes_atomic(args.output, text.encode("utf-8"), overwrite=args.force)
        print(f"bench: wrote {args.output}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def _size(scenes) -> str:
    sizes = sorted({(s.width, s.height) for s in scenes.values()})
    return ", ".join(f"{w} x {h}" for w, h in sizes)
