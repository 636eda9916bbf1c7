"""The Numba backend's raster kernel alone (``numba_kernels.rasterize``), view by view.

Renders each scene once with the Numba backend, keeps the inputs of its first ``rasterize``
call (a copy of every array, taken before any band is rasterized), then calls the kernel
again on them ``--repeat`` times, on this one thread, for every band of rows (all the
frame's groups in one call), each time on fresh copies of the buffers it writes. Prints per
view the least and the median CPU time of the calls (``time.thread_time``: the other
processes of a loaded machine move it much less than wall time), the pixels won and the
time per pixel won. The kernel runs without the rest of the frame, so its figures can be
compared run to run (an A/B: run it on both versions, alternately, and take the least);
the frame's own stage table is ``softraster bench``.

Timings only, no assertions; the 1-minute load average is printed (quote it with them).

    python benchmarks/numba_raster.py [SCENE ...] [--repeat 30]
"""

from __future__ import annotations

import argparse
import inspect
import os
import threading
import time

import numpy as np

import softraster as sr
from softraster.backends import numba_kernels as K
from softraster.figures import FIGURES, figure_scene

#: ``rasterize`` arguments it writes (indices into its argument tuple, ``lo, hi`` first).
_PARAMETERS = list(inspect.signature(K.rasterize.py_func).parameters)
WRITTEN = tuple(_PARAMETERS.index(name) for name in ("key", "winner", "stamp", "won", "won_count", "touched",
                                                       "touched_count"))
WON_COUNT, WON_START = _PARAMETERS.index("won_count"), _PARAMETERS.index("won_start")


def captured_call(scene) -> tuple:
    """The first ``rasterize`` call of a render of ``scene``: its arguments, arrays copied."""
    kernel, calls, lock = K.rasterize, [], threading.Lock()

    def keep(*args):
        with lock:  # (the groups' calls one after the other: the first copy sees no band rasterized)
            if not calls:
                calls.append(tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args))
            return kernel(*args)

    K.rasterize = keep
    try:
        sr.render(scene, "numba")
    finally:
        K.rasterize = kernel
    return calls[0]


def timed_call(args: tuple) -> tuple[float, int]:
    """CPU seconds of one call on every band (fresh copies of what it writes), pixels won."""
    fresh = list(args)
    for i in WRITTEN:
        fresh[i] = args[i].copy()
    t0 = time.thread_time()
    K.rasterize(0, args[WON_START].shape[0], *fresh[2:])
    return time.thread_time() - t0, int(fresh[WON_COUNT].sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", metavar="SCENE", help="figure views (default: every view of figures 1-3)")
    parser.add_argument("--repeat", type=int, default=30, metavar="N", help="timed calls per view (default 30)")
    args = parser.parse_args()
    scenes = args.scenes or [name for name in FIGURES if name.startswith(("fig1", "fig2", "fig3"))]
    print(f"rasterize alone, one thread, every band; {args.repeat} calls a view; load {os.getloadavg()[0]:.2f} before")
    print("| view | pixels won | CPU ms (min) | CPU ms (median) | ns per pixel won (min) |")
    print("| --- | --- | --- | --- | --- |")
    for name in scenes:
        call = captured_call(figure_scene(name))
        timed_call(call)  # (warm)
        times, won = zip(*(timed_call(call) for _ in range(args.repeat)))
        best = min(times)
        print(f"| {name} | {won[0]:,} | {best * 1e3:.3f} | {np.median(times) * 1e3:.3f} | {best * 1e9 / max(won[0], 1):.1f} |")
    print(f"- load {os.getloadavg()[0]:.2f} after")


if __name__ == "__main__":
    main()
