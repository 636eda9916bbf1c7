"""Time ``softraster.explain`` on single pixels, and the report's batch of pixel histories.

    python benchmarks/explain_pixel.py [--view fig3-lit-front] [--pixels 20] [--repeat 3]

Picks pixels at random (seed 0) among those the reference covers, times each query (best of
``--repeat``) and prints the median and the slowest, then times ``explain_pixels`` on a
cross-check report's worth of them (:data:`softraster.history_html.HISTORY_CAP`) with the
frame's tolerance given, as the report calls it. Prints; asserts nothing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import softraster as sr
from softraster.explain import explain_pixels
from softraster.figures import figure_scene
from softraster.history_html import HISTORY_CAP
from softraster.tolerance import compute_tolerance


def best_of(repeat: int, fn) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--view", default="fig3-lit-front", help="figure view (default fig3-lit-front)")
    parser.add_argument("--pixels", type=int, default=20, help="how many single pixels to time (default 20)")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs per pixel (default 3)")
    args = parser.parse_args()
    scene = figure_scene(args.view)
    frame = sr.render(scene)
    covered = np.argwhere(frame.covered)
    rng = np.random.default_rng(0)
    picks = [(int(x), int(y)) for y, x in covered[rng.choice(len(covered), args.pixels, replace=False)]]
    sr.explain(scene, *picks[0])  # warm up (imports, first allocations)
    single = [best_of(args.repeat, lambda p=p: sr.explain(scene, *p)) for p in picks]
    print(f"{args.view}: {sum(len(d.mesh.triangles()) for d in scene.draws):,} triangles, "
          f"{scene.width}x{scene.height}")
    print(f"explain, one pixel: median {1000 * np.median(single):.0f} ms, slowest {1000 * max(single):.0f} ms "
          f"({len(picks)} covered pixels, best of {args.repeat} each)")
    tolerance = compute_tolerance(scene)
    batch = [(int(x), int(y)) for y, x in covered[rng.choice(len(covered), HISTORY_CAP, replace=False)]]
    t = best_of(1, lambda: explain_pixels(scene, batch, tolerance=tolerance))
    print(f"explain_pixels, {len(batch)} pixels with the frame's tolerance given (a report's worth): {t:.2f} s")


if __name__ == "__main__":
    main()
