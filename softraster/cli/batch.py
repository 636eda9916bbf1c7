"""``softraster batch MANIFEST.toml -o DIR | --against GPU_DIR``: a corpus, rendered or cross-checked."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..wording import plural
from ._args import positive
from ._output import RULE_REPORT, check_report_folder, exit_status_help, report_folder

HELP = "render a corpus of scenes x sweeps from a TOML manifest, or cross-check a folder of GPU images against it"

DESCRIPTION = f"""\
Render every entry of a manifest (scenes crossed with sweeps of orbit angles, radius,
sizes, shading, indexed / soup drawing) into DIR, or cross-check a folder of images
rendered elsewhere (a GPU) against them.

A manifest is one or more [[sweep]] tables:

  [[sweep]]
  scenes = ["fig2-default", "fig3", "my-scene.toml"]   # views, sheets, scene files
  phi_degrees = [0, 90, 180, 270]                      # or phi = [...] in radians
  theta_degrees = 20
  radius = [3, 6]
  size = ["1280x720", "320x180"]
  shading = ["lit", "normals"]
  mode = ["indexed", "soup"]

A key left out keeps the scene's own value. Each entry has a stable id made of its
scene and parameters (fig3-lit-front_phi90_theta20_r3_320x180_normals_soup); the full
rules are in the module softraster.batch.manifest.

  softraster batch MANIFEST -o DIR
      writes DIR/<id>.png (with --bounds also DIR/<id>.npz, the per-pixel admissible
      colour bounds: numpy.load gives lower, upper, reason, covered, meta; the two
      files are a stored reference, as the pytest plugin's) and
      DIR/index.json: every entry's parameters, scene hash, the sha256 of each output
      and the softraster version. All files are written atomically. Run it again to
      resume: entries whose outputs are on disk with the recorded hash are skipped;
      missing, corrupted or stale ones (an edited scene file, another version) are
      rendered again.

      DIR is a folder of its own: a folder that exists, is not empty and has no
      index.json is never written into without --force (exit 3).

  softraster batch MANIFEST --against GPU_DIR [--report DIR]
      cross-checks GPU_DIR/<id>.png for every entry (as 'softraster crosscheck' does)
      and writes DIR/summary.html and DIR/summary.json, worst first, with a crosscheck
      report for each failing entry under DIR/entries/<id>/. With --corpus CORPUS_DIR
      (rendered with --bounds) the references and bounds stored there are used instead
      of rendering them, where they are up to date.
{RULE_REPORT}

Workers: by default --workers local processes (the usable cores); --dask ADDRESS sends
the same tasks to a dask.distributed scheduler (tcp://host:8786), --dask local starts a
LocalCluster of --workers processes (pip install 'softraster[dask]'). Workers send the
files' bytes back; only this process writes, so no shared file system is needed. The
outputs are byte-identical whichever runs them. The numba backend (default) gives the
same bits as numpy, the reference.

Progress goes to stderr: a bar with count, rate and ETA on a terminal, one line per
entry otherwise.

examples:
  softraster batch corpus.toml -o corpus/
  softraster batch corpus.toml -o corpus/ --bounds --workers 8
  softraster batch corpus.toml -o corpus/ --dask tcp://scheduler:8786
  softraster batch corpus.toml --against gpu-images/ --report gpu-report/
  softraster batch corpus.toml --against gpu-images/ --corpus corpus/   # no re-rendering

{exit_status_help(
    ok="every entry rendered or up to date; with --against, every difference explained",
    failed="with --against, unexplained pixels in some entry; or an entry that failed to render",
    bad_input="a manifest or scene-file error (the message names file, line and key), with --against "
              "a missing, unreadable or wrongly sized image, no dask.distributed for --dask",
    exists="-o names a non-empty folder that is not a batch folder (no index.json), without --force; "
           "--report names a non-empty folder that is not a softraster report",
)}
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("manifest", metavar="MANIFEST.toml", type=Path, help="the batch manifest")
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("-o", "--output", metavar="DIR", type=Path, help="render the corpus into DIR (resumes)")
    what.add_argument("--against", metavar="GPU_DIR", type=Path, help="cross-check GPU_DIR/<id>.png for every entry")
    parser.add_argument("--report", metavar="DIR", type=Path,
                        help="with --against: the summary's folder (default ./crosscheck-MANIFEST), replaced by the next run")
    parser.add_argument("--corpus", metavar="DIR", type=Path,
                        help="with --against: take the references and bounds from DIR (rendered with --bounds)")
    parser.add_argument("--bounds", action="store_true", help="also write DIR/<id>.npz, the admissible colour bounds")
    parser.add_argument("--subpixel-bits", type=int, default=8, choices=range(1, 17), metavar="BITS",
                        help="sub-pixel precision the bounds and the cross-check allow for (default 8; 4 on some GPUs)")
    parser.add_argument("--backend", choices=("numba", "numpy"), default="numba",
                        help="numba (default: compiled, the same bits as numpy) or numpy (the reference)")
    parser.add_argument("--workers", type=positive, metavar="N",
                        help="local worker processes (default: the usable cores); with --dask local, the cluster's")
    parser.add_argument("--dask", metavar="ADDRESS", help="run on a dask.distributed scheduler (tcp://host:8786), or 'local'")
    parser.add_argument("--force", "-f", action="store_true",
                        help="write into a folder that is not a batch folder, or start afresh where index.json is unreadable")


def _executor(args):
    from ..batch.executors import DaskExecutor, LocalExecutor

    if args.dask:
        return DaskExecutor(args.dask, workers=args.workers)
    return LocalExecutor(args.workers)


def run(args) -> int:
    from ..batch.manifest import load_manifest
    from ..batch.task import Options

    for name in ("report", "corpus"):
        if getattr(args, name) and not args.against:
            raise ValueError(f"--{name} goes with --against")
    manifest = load_manifest(args.manifest)
    options = Options(backend=args.backend, bounds=args.bounds, subpixel_bits=args.subpixel_bits)
    report = args.report or Path(f"crosscheck-{args.manifest.stem}")
    if args.against:
        check_report_folder(report)  # before any work
    executor = _executor(args)
    try:
        print(f"{args.manifest}: {plural(len(manifest.entries), 'entry', 'entries')} on {executor.description}",
              file=sys.stderr)
        if args.against:
            return _check(args, manifest, options, executor, report)
        return _render(args, manifest, options, executor)
    finally:
        close = getattr(executor, "close", None)
        close and close()


def _progress(total: int):
    from ..batch.progress import Progress

    return Progress(sys.stderr, total)


def _render(args, manifest, options, executor) -> int:
    from ..batch.corpus import render_corpus

    outcome = render_corpus(manifest, args.output, executor, options, args.force, _progress)
    for entry_id, message in outcome.failed.items():
        print(f"{entry_id}: failed: {message}", file=sys.stderr)
    print(f"{args.output}: {len(outcome.rendered)} rendered, {len(outcome.skipped)} up to date (skipped)"
          f"{f', {len(outcome.failed)} FAILED' if outcome.failed else ''}; index: {outcome.index}")
    return 1 if outcome.failed else 0


def _check(args, manifest, options, executor, report: Path) -> int:
    from ..batch.corpus import check_corpus

    with report_folder(report, "batch crosscheck summary") as building:
        outcome = check_corpus(manifest, args.against, building, executor, options, _progress, args.corpus)
    bad = [r for r in outcome.rows if r["status"] != "ok"]
    for r in bad[:10]:  # a failing entry's message starts with its verdict, FAIL
        message = r.get("message", "")
        print(f"{r['id']}: {message if message.startswith(r['status']) else r['status'] + ': ' + message}")
    if len(bad) > 10:
        print(f"... and {len(bad) - 10} more (see the summary)")
    counts = {}
    for r in outcome.rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    print(f"{plural(len(outcome.rows), 'entry', 'entries')}: {', '.join(f'{n} {s}' for s, n in counts.items())}; "
          f"summary: {report / 'summary.html'}")
    return outcome.exit_code()
