"""Throughput of ``softraster batch``: images per second for the figures at 1280 x 720.

Renders one corpus, the eleven figure views (fig1 ... fig4, the roll included) each at four
orbit angles (``phi_degrees = [0, 90, 180, 270]``: 44 images), with the Numba backend,

* on 1 local worker process,
* on 2 local worker processes,
* through a local Dask cluster (``LocalCluster``, 2 worker processes, 1 thread each),

all in one run, into fresh temporary folders, and prints a Markdown table. Times are wall
times of the whole ``render_corpus`` call: worker start-up (importing softraster, loading
the cached Numba kernels and the Armadillo once per worker) included; the Dask cluster's own
start is printed apart. The outputs of the three runs are checked to be byte-identical.

    python benchmarks/batch_throughput.py [--phi 0 90 180 270] [--backend numba]

Nothing here asserts a time. On a shared machine the figures move with the other load:
say so when quoting them.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from softraster.batch import DaskExecutor, LocalExecutor, Options, parse_manifest, render_corpus, usable_cores


def _bytes(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--phi", type=float, nargs="+", default=[0, 90, 180, 270], help="orbit angles (degrees) per figure")
    parser.add_argument("--backend", choices=("numba", "numpy"), default="numba")
    args = parser.parse_args()
    text = f'[[sweep]]\nscenes = ["fig1", "fig2", "fig3", "fig4"]\nphi_degrees = {[float(p) for p in args.phi]}\n'
    manifest = parse_manifest(text, name="figures.toml")
    n = len(manifest.entries)
    options = Options(backend=args.backend)
    print(f"{n} images (11 figure views x {len(args.phi)} angles, 1280 x 720, backend {args.backend}); "
          f"{usable_cores()} usable cores, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; "
          f"Python {platform.python_version()}", flush=True)

    # compile (or load) the Numba kernels once here, so no run below pays the first compile
    if args.backend == "numba":
        from softraster.figures import figure_scene
        from softraster.render import render

        render(figure_scene("fig2-top", width=64, height=36), "numba")

    rows, outputs = [], []
    with tempfile.TemporaryDirectory(prefix="softraster-batch-bench-") as tmp:
        runs = [("local, 1 worker", lambda: LocalExecutor(1)), ("local, 2 workers", lambda: LocalExecutor(2)),
                ("Dask LocalCluster, 2 workers", lambda: DaskExecutor("local", workers=2))]
        for k, (label, make) in enumerate(runs):
            t0 = time.perf_counter()
            executor = make()
            start = time.perf_counter() - t0
            out = Path(tmp) / f"run{k}"
            try:
                t0 = time.perf_counter()
                outcome = render_corpus(manifest, out, executor, options)
                seconds = time.perf_counter() - t0
            finally:
                getattr(executor, "close", lambda: None)()
            if outcome.failed:
                print(f"{label}: {len(outcome.failed)} entries failed: {outcome.failed}", file=sys.stderr)
                return 1
            outputs.append(_bytes(out))
            rows.append((label, seconds, n / seconds, start))
            print(f"  {label}: {seconds:.1f} s", flush=True)
    identical = all(o == outputs[0] for o in outputs)
    print()
    print("| executor | images | seconds | images/s | executor start s |")
    print("| --- | --- | --- | --- | --- |")
    for label, seconds, rate, start in rows:
        print(f"| {label} | {n} | {seconds:.1f} | {rate:.2f} | {start:.1f} |")
    print()
    print(f"outputs (PNGs and index.json) byte-identical across the three runs: {identical}")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
