"""Cross-check every figure against the GL backend and print a Markdown table.

    python benchmarks/crosscheck_figures.py [--with-roll]

Per figure: pixels covered by the reference and by GL (and by only one of them), the largest
colour difference where both cover, the cross-check's classes, and the share of covered
pixels whose tolerance admits more than +-1 (the model's tightness). Needs OpenGL (Mesa
llvmpipe here, the GPU's driver elsewhere). Prints; asserts nothing.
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
    parser.add_argument("--with-roll", action="store_true", help="include fig4-roll (a few minutes in NumPy)")
    args = parser.parse_args()
    from softraster.gl_context import create_context

    ctx = create_context()
    names = [n for n in FIGURES if args.with_roll or n != "fig4-roll"]
    rows = []
    renderer = "?"
    for name in names:
        t = time.perf_counter()
        scene = figure_scene(name)
        ref = sr.render(scene)
        gl = sr.render(scene, "gl", ctx=ctx, primitive_ids=True)
        renderer = gl.renderer
        result = crosscheck(scene, gl.color, other_name=gl.renderer, reference=ref)
        both = ref.covered & gl.covered
        diff = np.abs(ref.color.astype(int) - gl.color.astype(int)).max(axis=2)
        c = result.counts
        rows.append(
            f"| {name} | {int(ref.covered.sum()):,} | {int((ref.covered & ~gl.covered).sum())} / "
            f"{int((gl.covered & ~ref.covered).sum())} | {int(diff[both].max()) if both.any() else 0} | "
            f"{c['rounding']:,} | {c['edge']:,} | {c['depth']:,} | {c['interpolation']:,} | {c['unexplained']:,} | "
            f"{100 * result.loose_fraction():.2f} % | {time.perf_counter() - t:.1f} s |"
        )
        print(rows[-1], flush=True)
    ctx.release()
    print(f"\nagainst {renderer}, 1280 x 720, 8 sub-pixel bits\n")
    print("| view | covered (reference) | only reference / only GL | max colour diff | rounding | edge | depth | "
          "interpolation | unexplained | admit > +-1 | time |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
