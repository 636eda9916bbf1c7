"""Where a Numba frame of a scene spends its time, kernel by kernel and thread by thread.

Renders the scene (default: the roll, ``fig4-roll``, indexed) a few times warm with the Numba
backend and, for the fastest frame, prints per kernel the calls, the wall seconds and the
CPU seconds of its calls (``time.thread_time`` of the thread that ran it), and per thread
its busy seconds against the frame's: on several threads, how much of the frame each
thread spent in kernels (the rest is Python, waiting, or other processes holding the CPU),
and whether a batch's raster and shade ran beside the next batch's vertex stage and setup.

    python benchmarks/numba_roll_kernels.py [SCENE] [--mode indexed|soup] [--repeat 5]

Run it with ``NUMBA_NUM_THREADS=1`` for the one-thread costs. Nothing here asserts a time;
on a shared machine the figures move with the other load (the 1-minute load average is
printed: say so when quoting them).
"""

from __future__ import annotations

import argparse
import os
import threading
import time
from collections import defaultdict

from softraster.backends import numba_backend, numba_kernels
from softraster.figures import figure_scene

#: The kernels the backend calls through ``numba_backend.K``.
KERNELS = ("vertex_stage", "setup_triangles", "draw_stages", "rasterize", "shade_pixels", "finish_pixels")


class Timed:
    """``numba_kernels`` with each of :data:`KERNELS` wrapped to log ``(name, thread, wall
    start, wall end, cpu seconds)``; everything else passes through."""

    def __init__(self, log: list):
        self._log = log

    def __getattr__(self, name):
        kernel = getattr(numba_kernels, name)
        if name not in KERNELS:
            return kernel

        def timed(*args):
            t0, c0 = time.perf_counter(), time.thread_time()
            kernel(*args)
            self._log.append((name, threading.get_ident(), t0, time.perf_counter(), time.thread_time() - c0))

        return timed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", default="fig4-roll")
    parser.add_argument("--mode", default="indexed", choices=["indexed", "soup"])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    scene = figure_scene(args.scene, args.mode)
    numba_backend.render(scene).color  # compile or load the kernels; the buffers' first use
    log: list = []
    numba_backend.K = Timed(log)
    best = None
    for _ in range(args.repeat):
        log.clear()
        t0 = time.perf_counter()
        numba_backend.render(scene).color
        frame = time.perf_counter() - t0
        if best is None or frame < best[0]:
            best = (frame, list(log))
    numba_backend.K = numba_kernels
    frame, log = best
    per_kernel = defaultdict(lambda: [0, 0.0, 0.0])
    busy = defaultdict(float)
    for name, thread, start, end, cpu in log:
        per_kernel[name][0] += 1
        per_kernel[name][1] += end - start
        per_kernel[name][2] += cpu
        busy[thread] += end - start
    print(f"{args.scene} {args.mode}, {scene.width} x {scene.height}: fastest of {args.repeat} warm frames "
          f"{frame * 1e3:.1f} ms, {numba_backend.thread_count()} thread(s), load {os.getloadavg()[0]:.2f}")
    print("| kernel | calls | wall ms | cpu ms |\n| --- | --- | --- | --- |")
    for name, (calls, wall, cpu) in per_kernel.items():
        print(f"| {name} | {calls} | {wall * 1e3:.1f} | {cpu * 1e3:.1f} |")
    main_thread = threading.get_ident()
    for thread, seconds in sorted(busy.items(), key=lambda item: item[0] != main_thread):
        who = "calling thread" if thread == main_thread else "pool thread"
        print(f"- {who}: in kernels {seconds * 1e3:.1f} ms of the frame's {frame * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
