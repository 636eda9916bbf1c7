"""How long the Numba backend's kernels take to compile from nothing, kernel by kernel.

One fresh process with an empty Numba cache directory renders a scene with the Numba backend
(the frame kernels), then its bounds (``render(..., tolerance=True)``: the bounds kernels), and
records Numba's own compile events (``numba.core.event``, ``"numba:compile"``): the time each
dispatcher spent compiling, with (``incl``) and without (``self``) the other dispatchers its
compile called (helpers that are not inlined compile inside their caller's). Times are the
compiling thread's CPU time (``time.thread_time``: a compile runs on one thread), which the
other processes of a loaded machine move much less than the wall time (printed too). ``--passes`` adds
the compiler passes that took longest (``"numba:run_pass"``, summed over every kernel; a pass's
time includes the passes it runs, as inlining a helper runs the helper's front end; LLVM's
optimisation and code generation are not passes and show as the rest).

Timings only, no assertions; run it quiet (`uptime`), the figures move with load.

    python benchmarks/numba_compile.py [--scene fig3-lit-front] [--passes 12]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

CHILD = r"""
import json, sys, time
from collections import defaultdict
from numba.core import event
import softraster as sr
from softraster.figures import figure_scene

compiles, passes, stack, pass_starts = [], defaultdict(float), [], []

class Compiles(event.Listener):
    def on_start(self, ev):
        stack.append([ev.data["dispatcher"].py_func.__qualname__, time.thread_time(), 0.0])
    def on_end(self, ev):
        name, t0, inner = stack.pop()
        took = time.thread_time() - t0
        if stack:
            stack[-1][2] += took
        compiles.append({"kernel": name, "phase": phase, "incl": took, "self": took - inner})

class Passes(event.Listener):  # (passes nest: inlining a helper runs its front end's passes)
    def on_start(self, ev):
        pass_starts.append(time.thread_time())
    def on_end(self, ev):
        passes[ev.data["name"]] += time.thread_time() - pass_starts.pop()

event.register("numba:compile", Compiles())
event.register("numba:run_pass", Passes())
scene = figure_scene(sys.argv[1])
walls = {}
for phase, kwargs in (("frame", {}), ("bounds", {"tolerance": True})):
    t0 = time.perf_counter()
    sr.render(scene, "numba", **kwargs)
    walls[phase] = time.perf_counter() - t0
print(json.dumps({"compiles": compiles, "passes": passes, "walls": walls}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="fig3-lit-front", help="figure scene rendered (default fig3-lit-front)")
    parser.add_argument("--passes", type=int, default=0, metavar="N", help="also list the N slowest compiler passes")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", CHILD, args.scene], env=env, check=True, capture_output=True,
                             text=True)
        wall = time.perf_counter() - t0
    r = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"{args.scene}, Numba backend, empty cache (load average {load:.2f} before): {wall:.1f} s wall; "
          f"first frame {r['walls']['frame']:.1f} s, first bounds {r['walls']['bounds']:.1f} s")
    for phase in ("frame", "bounds"):
        rows = [c for c in r["compiles"] if c["phase"] == phase]
        total = sum(c["self"] for c in rows)
        print(f"\n{phase} kernels: {total:.1f} s compiling (CPU)")
        for c in sorted(rows, key=lambda c: -c["self"]):
            print(f"  {c['kernel']:<28} self {c['self']:6.2f} s   incl {c['incl']:6.2f} s")
    if args.passes:
        print(f"\nslowest compiler passes (all kernels):")
        for name, took in sorted(r["passes"].items(), key=lambda kv: -kv[1])[:args.passes]:
            print(f"  {name:<40} {took:6.2f} s")


if __name__ == "__main__":
    main()
