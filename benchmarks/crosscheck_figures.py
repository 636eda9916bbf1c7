"""Cross-check every figure against the GL backend and print a Markdown table.

    python benchmarks/crosscheck_figures.py [--with-roll] [--backend numba|numpy] [--repeat N] [VIEW ...]

Per figure: pixels covered by the reference and by GL (and by only one of them), the largest
colour difference where both cover, the cross-check's classes, the share of covered
pixels whose tolerance admits more than +-1 (the model's tightness), and the time of the
cross-check (reference render, bounds and classification, by --backend; the GL image is
rendered before the clock starts): the minimum of --repeat warm runs, after one warm-up
run (``--repeat 0``: the one run), and the GL render's own time. Needs OpenGL (Mesa llvmpipe here, the GPU's driver
elsewhere). Prints; asserts nothing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import softraster as sr
from softraster.crosscheck import crosscheck
from softraster.figures import FIGURES, figure_scene


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("views", nargs="*", metavar="VIEW", help="figure views (default: every view of figures 1-3)")
    parser.add_argument("--with-roll", action="store_true", help="include fig4-roll (a few minutes with --backend numpy)")
    parser.add_argument("--backend", choices=("numba", "numpy"), default="numba",
                        help="computes the reference and the bounds (default: numba)")
    parser.add_argument("--repeat", type=int, default=1, help="warm cross-checks timed per view, after a warm-up run (default 1; 0: the one run "
                        "is timed)")
    args = parser.parse_args()
    from softraster.gl_context import create_context

    ctx = create_context()
    names = args.views or [n for n in FIGURES if args.with_roll or n != "fig4-roll"]
    rows = []
    renderer = "?"
    for name in names:
        scene = figure_scene(name)
        t = time.perf_counter()
        gl = sr.render(scene, "gl", ctx=ctx, primitive_ids=True)
        gl_seconds = time.perf_counter() - t
        renderer = gl.renderer
        times = []
        for _ in range(1 + args.repeat):  # (--repeat 0: one cold run, e.g. the roll by the definition)
            t = time.perf_counter()
            result = crosscheck(scene, gl.color, other_name=gl.renderer, backend=args.backend)
            times.append(time.perf_counter() - t)
        ref = result.reference
        both = ref.covered & gl.covered
        diff = np.abs(ref.color.astype(int) - gl.color.astype(int)).max(axis=2)
        c = result.counts
        rows.append(
            f"| {name} | {int(ref.covered.sum()):,} | {int((ref.covered & ~gl.covered).sum())} / "
            f"{int((gl.covered & ~ref.covered).sum())} | {int(diff[both].max()) if both.any() else 0} | "
            f"{c['rounding']:,} | {c['edge']:,} | {c['depth']:,} | {c['interpolation']:,} | {c['unexplained']:,} | "
            f"{100 * result.loose_fraction():.2f} % | {min(times[1:] or times):.3f} s | {gl_seconds:.3f} s |"
        )
        print(rows[-1], flush=True)
    ctx.release()
    print(f"\nagainst {renderer}, 1280 x 720, 8 sub-pixel bits; cross-check by {args.backend}, "
          f"min of {args.repeat} warm run(s)\n")
    print("| view | covered (reference) | only reference / only GL | max colour diff | rounding | edge | depth | "
          "interpolation | unexplained | admit > +-1 | cross-check | GL render |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
