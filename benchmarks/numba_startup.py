"""How long a fresh process takes to render figure 4 with the Numba backend, and its peak memory.

Three fresh processes, each ``import softraster; render(figure_scene('fig4-roll'), 'numba')``:

1. with an empty Numba cache directory (everything is compiled: the cold start);
2. again with that directory (the kernels are loaded from the cache: the usual start);
3. ``softraster render fig4-roll --backend numba`` through the CLI, writing a PNG.

Prints wall time, the time inside ``render`` and the peak resident memory of each. Timings
only, no assertions.

    python benchmarks/numba_startup.py [--mode indexed|soup]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

CHILD = """
import json, resource, sys, time
t0 = time.perf_counter()
import softraster as sr
from softraster.figures import figure_scene
scene = figure_scene("fig4-roll", sys.argv[1])
t1 = time.perf_counter()
frame = sr.render(scene, "numba")
t2 = time.perf_counter()
print(json.dumps({"import_and_scene": t1 - t0, "render": t2 - t1, "covered": int(frame.covered.sum()),
                  "maxrss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def child(env, mode):
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", CHILD, mode], env=env, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    return wall, json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", choices=["indexed", "soup"], default="indexed")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out_dir:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        print(f"fig4-roll ({args.mode}), Numba backend, fresh processes (load average {os.getloadavg()[0]:.2f})")
        for label in ("empty Numba cache (compiles)", "warm Numba cache"):
            wall, r = child(env, args.mode)
            print(f"- {label}: {wall:.2f} s wall; import + scene {r['import_and_scene']:.2f} s, render "
                  f"{r['render']:.2f} s; peak RSS {r['maxrss_mib']:.0f} MiB; {r['covered']:,} pixels covered")
        png = os.path.join(out_dir, "roll.png")
        cmd = [sys.executable, "-m", "softraster", "render", "fig4-roll", "-o", png, "--backend", "numba",
               "--mode", args.mode]
        t0 = time.perf_counter()
        subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
        print(f"- `softraster render fig4-roll --backend numba --mode {args.mode}` (warm cache): "
              f"{time.perf_counter() - t0:.2f} s wall")


if __name__ == "__main__":
    main()
