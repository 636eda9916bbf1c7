"""What a diagnosis costs: plant a mistake in the GL render of each figure-3 view, cross-check
it and diagnose it, and print a Markdown table.

    python benchmarks/diagnose_figures.py [--views fig3-lit-front,...] [--width 1280 --height 720]

Planted mistakes, each in a GL render: the rows flipped (an image mistake: no render), the
winding reversed and (lit views) the light negated (program mistakes: a render each). Times are wall-clock seconds of
``crosscheck`` and of ``diagnose`` alone, each with the process's CPU seconds in brackets
(on a shared machine the steadier figure). Needs OpenGL. Prints; asserts nothing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import softraster as sr
from softraster.crosscheck import crosscheck
from softraster.diagnose import diagnose
from softraster.figures import SHEETS, figure_scene
from softraster.mesh import SimpleMeshData


def _plants(scene, ctx):
    gl = sr.render(scene, "gl", ctx=ctx).color
    yield "rows flipped", np.ascontiguousarray(gl[::-1])
    mesh = scene.draws[0].mesh
    cw = SimpleMeshData(mesh.positions, mesh.colors, mesh.normals, mesh.indices.reshape(-1, 3)[:, ::-1].ravel())
    yield "winding reversed", sr.render(scene.replace(draws=[sr.Draw(cw, shading=scene.draws[0].shading)]), "gl", ctx=ctx).color
    if scene.draws[0].shading == "lit":
        negated = sr.DirectionalLight(-scene.light.direction, scene.light.diffuse, scene.light.ambient, normalize=False)
        yield "light negated", sr.render(scene.replace(light=negated), "gl", ctx=ctx).color


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--views", default=",".join(v for row in SHEETS["fig3"] for v in row))
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--backend", default="auto", help="renders the program mistakes (numpy, numba or auto)")
    args = parser.parse_args()
    from softraster.gl_context import create_context

    ctx = create_context()
    print(f"{args.width} x {args.height}, program mistakes rendered by {args.backend}\n")
    print("| view | planted | unexplained | crosscheck s (CPU) | diagnose s (CPU) | full checks | top line |")
    print("|---|---|---|---|---|---|---|")
    for view in args.views.split(","):
        scene = figure_scene(view, width=args.width, height=args.height)
        for planted, image in _plants(scene, ctx):
            t0, c0 = time.perf_counter(), time.process_time()
            result = crosscheck(scene, image)
            t1, c1 = time.perf_counter(), time.process_time()
            d = diagnose(scene, result, backend=args.backend)
            t2, c2 = time.perf_counter(), time.process_time()
            full = sum(f.checked == "full" and f.mistake.kind == "program" for f in d.tested)
            print(f"| {view} | {planted} | {result.unexplained:,} | {t1 - t0:.2f} ({c1 - c0:.2f}) | {t2 - t1:.2f} ({c2 - c1:.2f}) | {full} | "
                  f"{d.lines()[0]} |", flush=True)
    ctx.release()


if __name__ == "__main__":
    main()
