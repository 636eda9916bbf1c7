"""Time `compare --deviation D` (softraster.compare.position_deviation_compare) against D.

Three 1280 x 720 pairs: a rendered figure against itself shifted by one pixel (a GPU's edge
differences), the same with 2 % of pixels replaced by random colours (real errors), and two
unrelated noise images (the search's worst case: every channel of every pixel lies inside
its window's range, and almost no colour has a match). Prints one line per pair and D:

    python benchmarks/compare_deviation.py [--deviations 1,4,32,128,719]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from softraster.compare import position_deviation_compare
from softraster.figures import figure_scene
from softraster.render import render


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--deviations", default="1,4,32,128,719", help="comma-separated D values")
    parser.add_argument("--threshold", type=int, default=1)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    ref = render(figure_scene("fig3-lit-front")).color
    shifted = np.roll(ref, 1, axis=1)
    broken = shifted.copy()
    bad = rng.random(ref.shape[:2]) < 0.02
    broken[bad] = rng.integers(0, 256, size=(int(bad.sum()), 3), dtype=np.uint8)
    noise_a = rng.integers(0, 256, size=ref.shape, dtype=np.uint8)
    noise_b = rng.integers(0, 256, size=ref.shape, dtype=np.uint8)
    pairs = {"fig3 vs shifted 1 px": (ref, shifted), "... and 2 % wrong pixels": (ref, broken), "noise vs noise": (noise_a, noise_b)}
    for name, (a, b) in pairs.items():
        for d in (int(x) for x in args.deviations.split(",")):
            t0 = time.perf_counter()
            ua, ub = position_deviation_compare(a, b, args.threshold, d)
            seconds = time.perf_counter() - t0
            print(f"{name:26s} D = {d:4d}: {seconds:8.2f} s, failing pixels {int((ua | ub).sum()):,}", flush=True)


if __name__ == "__main__":
    main()
