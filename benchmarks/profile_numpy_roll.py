"""Where the NumPy reference spends its time on figure 4 (the roll of 400 Armadillos).

Runs one draw of the roll (draw 210, near the middle) step by step with the reference's own
functions and prints the median time of each step over a few repeats, per draw and scaled to
the 400 draws; then a cProfile summary of ``render_numpy`` on 40 of the draws. Timings only,
no assertions.

    python benchmarks/profile_numpy_roll.py [--repeat 5] [--mode indexed|soup]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import statistics
import time

import numpy as np

from softraster.figures import figure_scene
from softraster.pipeline import clip, depth, raster, render, setup, shade, vertex


def timed(steps, name, fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    steps.append((name, statistics.median(times)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--mode", choices=["indexed", "soup"], default="indexed")
    args = parser.parse_args()
    r = args.repeat

    scene = figure_scene("fig4-roll", args.mode)
    draw = scene.draws[210]
    mesh = draw.mesh
    w, h = scene.width, scene.height
    steps = []
    pcw, nm = timed(steps, "scene.uniforms (matrices, normal matrix)", lambda: scene.uniforms(draw), r)
    bounds = render.mesh_bounds(mesh)  # once per mesh and frame
    timed(steps, "draw_outside_frustum (bounds test)", lambda: render.draw_outside_frustum(scene, draw, bounds), r)
    once = timed(steps, "render.MeshOnce.of (once per mesh and frame)", lambda: render.MeshOnce.of(mesh), r)
    vs = timed(steps, "vertex.run_vertex_stage (positions)",
               lambda: vertex.run_vertex_stage(mesh, pcw, nm, once.pos_columns), r)
    tri = timed(steps, "vertex.assemble_triangles (uint32 -> (T,3) int64)", lambda: vertex.assemble_triangles(mesh), r)
    timed(steps, "first_seq + arange(T)", lambda: np.arange(tri.shape[0], dtype=np.int64), r)
    planes = clip.clip_planes(w, h)
    code = timed(steps, "clip.outcodes (per vertex)", lambda: clip.outcodes(vs.pos_clip, planes), r)
    timed(steps, "classify: code[tri[:, k]] gathers and tests", lambda: (code[tri[:, 0]] | code[tri[:, 1]] | code[tri[:, 2]]) == 0, r)
    win = timed(steps, "setup.to_window (divide, viewport; the snap, depth and 1/w are left to when read)", lambda: setup.to_window(vs.pos_clip, w, h, clip.GUARD_BAND_PX), r)
    seq = np.arange(tri.shape[0], dtype=np.int64)
    t0, t1, t2 = tri[:, 0], tri[:, 1], tri[:, 2]
    timed(steps, "setup: snap x of every vertex (WindowVertices.x_fix, first read)", lambda: win.at("x_fix", tri.T), r)
    xg = timed(steps, "setup: gather x_fix of 3 corners", lambda: np.stack([win.x_fix[t0], win.x_fix[t1], win.x_fix[t2]]), r)
    lo, hi = timed(steps, "setup: min / max of x over the corners", lambda: (xg.min(axis=0), xg.max(axis=0)), r)
    x0, x1 = timed(steps, "setup: centre_range in x (floor divisions)", lambda: setup.centre_range(lo, hi, w), r)
    timed(steps, "setup: valid of 3 corners, flatnonzero",
          lambda: np.flatnonzero((x0 <= x1) & win.valid[t0] & win.valid[t1] & win.valid[t2]), r)
    tris = timed(steps, "setup.setup_triangles (all of it)",
                 lambda: setup.setup_triangles(win, tri, seq, scene.cull_back_faces, w, h), r)
    fb = render.FrameBuffers(scene)

    def raster_and_shade():
        for frags in raster.rasterize(tris, w):
            corners = tris.tri[frags.tri]
            bary = raster.barycentrics(frags, tris)
            d24 = raster.depth24(bary, win.z_win[corners])
            key = depth.fragment_keys(d24, tris.seq[frags.tri], True)
            won = depth.depth_test(fb.key, frags.pix, key)
            weights = shade.perspective_weights(bary[won], win.inv_w[corners[won]])
            shade.interpolate(weights, vs.varyings(corners[won].ravel()).reshape(-1, 3, 6))

    timed(steps, f"raster + depth + shade ({len(tris)} triangles kept)", raster_and_shade, r)
    timed(steps, "FrameBuffers.to_frame (once per frame)", lambda: fb.to_frame(scene, render.draw_offsets(scene), "x"), r)

    n = len(scene.draws)
    print(f"fig4-roll ({args.mode}), draw 210 of {n}: {mesh.vertex_count:,} vertices, {mesh.triangle_count:,} "
          f"triangles, {len(tris)} kept; median of {r}\n")
    print(f"| step | ms per draw | s per frame (x {n}) |")
    print("| --- | --- | --- |")
    for name, t in steps:
        per_frame = t if "once per" in name else t * n
        print(f"| {name} | {t * 1e3:.2f} | {per_frame:.2f} |")

    sub = scene.replace(draws=scene.draws[::10])
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.runcall(render.render_numpy, sub)
    total = time.perf_counter() - t0
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(15)
    print(f"\ncProfile of render_numpy on {len(sub.draws)} of the draws ({total:.2f} s, x{n / len(sub.draws):.0f} "
          "for the frame):\n")
    print(out.getvalue())


if __name__ == "__main__":
    main()
