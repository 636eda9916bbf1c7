"""Cross-check every figure against the GL backend and print a Markdown table.

    python benchmarks/crosscheck_figures.py [--with-roll] [--backend numba[,numpy]] [--repeat N] [VIEW ...]

Per figure: pixels covered by the reference and by GL (and by only one of them), the largest
colour difference where both cover, the cross-check's classes, the share of covered
pixels whose tolerance admits more than +-1 (the model's tightness), and the time of the
cross-check (reference render, bounds and classification, by each --backend, the backends
taking turns; the GL image is rendered before the clock starts): the minimum of --repeat
warm runs, after one warm-up run (``--repeat 0``: the one run), and a warm GL render's own
time. A row whose backends' bounds or classes differ says so. Needs OpenGL (Mesa llvmpipe
here, the GPU's driver elsewhere). Prints; asserts nothing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import softraster as sr
from softraster.compare import max_channel_diff
from softraster.crosscheck import crosscheck
from softraster.figures import FIGURES, figure_scene


def _backends(text: str) -> list:
    names = text.split(",")
    for name in names:
        if name not in ("numba", "numpy"):
            raise argparse.ArgumentTypeError(f"backend must be numba or numpy, got {name!r}")
    return names


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("views", nargs="*", metavar="VIEW", help="figure views (default: every view of figures 1-3)")
    parser.add_argument("--with-roll", action="store_true", help="include fig4-roll (a few minutes with --backend numpy)")
    parser.add_argument("--backend", type=_backends, default=["numba"], metavar="numba[,numpy]",
                        help="compute the reference and the bounds: one backend, or both, taking turns (default: numba)")
    parser.add_argument("--repeat", type=int, default=1, help="warm cross-checks timed per view and backend, after a "
                        "warm-up run (default 1; 0: the one run is timed)")
    args = parser.parse_args()
    from softraster.gl_context import create_context

    ctx = create_context()
    names = args.views or [n for n in FIGURES if args.with_roll or n != "fig4-roll"]
    rows = []
    renderer = "?"
    for name in names:
        scene = figure_scene(name)
        gl = sr.render(scene, "gl", ctx=ctx, primitive_ids=True)
        t = time.perf_counter()
        sr.render(scene, "gl", ctx=ctx)  # (warm: what a cross-check against GL adds)
        gl_seconds = time.perf_counter() - t
        renderer = gl.renderer
        times, results = {b: [] for b in args.backend}, {}
        for run in range(1 + args.repeat):  # (--repeat 0: one cold run, e.g. the roll by the definition)
            for backend in args.backend:  # taking turns
                t = time.perf_counter()
                results[backend] = crosscheck(scene, gl.color, other_name=gl.renderer, backend=backend)
                if run or not args.repeat:
                    times[backend].append(time.perf_counter() - t)
        result = results[args.backend[0]]
        same = all(np.array_equal(r.classes, result.classes) and np.array_equal(r.tolerance.lower, result.tolerance.lower)
                   and np.array_equal(r.tolerance.upper, result.tolerance.upper) for r in results.values())
        ref = result.reference
        both = ref.covered & gl.covered
        diff = max_channel_diff(ref.color, gl.color)
        c = result.counts
        rows.append(
            f"| {name} | {int(ref.covered.sum()):,} | {int((ref.covered & ~gl.covered).sum())} / "
            f"{int((gl.covered & ~ref.covered).sum())} | {int(diff[both].max()) if both.any() else 0} | "
            f"{c['rounding']:,} | {c['edge']:,} | {c['depth']:,} | {c['interpolation']:,} | {c['unexplained']:,} | "
            f"{100 * result.loose_fraction():.2f} % | " + " | ".join(f"{min(times[b]):.3f} s" for b in args.backend)
            + f" | {gl_seconds:.3f} s |" + ("" if same else " DIFFERENT BOUNDS |")
        )
        print(rows[-1], flush=True)
    ctx.release()
    print(f"\nagainst {renderer}, 1280 x 720, 8 sub-pixel bits; cross-check (reference, bounds, classes) by "
          f"{' and '.join(args.backend)}, min of {max(args.repeat, 1)} run(s){' after a warm-up' if args.repeat else ''}\n")
    print("| view | covered (reference) | only reference / only GL | max colour diff | rounding | edge | depth | "
          "interpolation | unexplained | admit > +-1 | " + " | ".join(f"cross-check {b}" for b in args.backend)
          + " | GL render |")
    print("|---" * (11 + len(args.backend)) + "|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
