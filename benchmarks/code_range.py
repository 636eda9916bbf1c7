"""The bounds' candidate shading: ``tolerance._code_range`` (NumPy) against its Numba twin
``numba_bounds_shade.code_range``, on the candidates of pass 2 of ``compute_tolerance``.

For each scene the candidates are found once (pass 1 as ``compute_tolerance`` does it); then
both shade all of them, alternately, ``--repeat`` times, and the minimum and median of each
are printed with the machine's load (``os.getloadavg``) and the speed-ups. The Numba twin
runs on one thread and on two (``n_threads=2``): the wrapper's gathers included. The results are
checked to be bit-identical.

    python benchmarks/code_range.py [SCENE ...] [--width 1280 --height 720] [--repeat 5]

SCENE is a figure view (``softraster scenes``) or ``fig4-roll:N``: N draws spread over the
roll (every 400 // N-th). Nothing here asserts a time; on a shared machine the figures move
with the other load: say so when quoting them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import replace

import numpy as np

from softraster import tolerance
from softraster.figures import figure_scene


def candidates(scene, bits):
    """``[(batch, cand), ...]``: pass 2's candidates of ``scene``, as ``compute_tolerance``
    selects them (its own pass 1 and selection)."""
    blocker = tolerance._blockers(scene, bits)
    out = []
    for bt in tolerance._fragments(scene, bits):
        cand = tolerance._candidates(scene, bt, blocker, bt.frags.pix)
        if np.any(cand):
            out.append((bt, cand))
    return out


def load_scene(name, width, height):
    if name.startswith("fig4-roll:"):
        scene = figure_scene("fig4-roll", width=width, height=height)
        step = max(1, len(scene.draws) // int(name.split(":")[1]))
        return replace(scene, draws=scene.draws[::step])
    return figure_scene(name, width=width, height=height)


def main():
    from softraster.backends import numba_bounds_shade

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenes", nargs="*", default=["fig3-lit-front", "fig4-roll:8"])
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--bits", type=int, default=8)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    twins = {"numpy": tolerance._code_range, "numba": numba_bounds_shade.code_range,
             "numba 2 threads": lambda *a: numba_bounds_shade.code_range(*a, n_threads=2)}
    print("| scene | candidates | " + " | ".join(f"{k} min / median ms" for k in twins) + " | speed-up (min) | load |")
    print("|---|---|" + "---|" * len(twins) + "---|---|")
    for name in args.scenes:
        scene = load_scene(name, args.width, args.height)
        work = candidates(scene, args.bits)
        results = {k: [f(scene, bt, cand, args.bits) for bt, cand in work] for k, f in twins.items()}  # (warm-up)
        for k in twins:
            for (e_lo, e_hi), (a_lo, a_hi) in zip(results["numpy"], results[k]):
                assert np.array_equal(e_lo.view(np.uint64), a_lo.view(np.uint64))
                assert np.array_equal(e_hi.view(np.uint64), a_hi.view(np.uint64))
        times = {k: [] for k in twins}
        for _ in range(args.repeat):
            for k, f in twins.items():  # alternately
                t0 = time.perf_counter()
                for bt, cand in work:
                    f(scene, bt, cand, args.bits)
                times[k].append(time.perf_counter() - t0)
        n_cand = sum(int(cand.sum()) for _, cand in work)
        ms = {k: (1e3 * min(v), 1e3 * statistics.median(v)) for k, v in times.items()}
        load = "/".join(f"{x:.2f}" for x in os.getloadavg())
        cells = " | ".join(f"{lo:.1f} / {med:.1f}" for lo, med in ms.values())
        ratios = ", ".join(f"{ms['numpy'][0] / ms[k][0]:.1f}x" for k in twins if k != "numpy")
        print(f"| {name} | {n_cand:,} | {cells} | {ratios} | {load} |")


if __name__ == "__main__":
    main()
