"""``softraster compare A B``: how two images differ, and whether within a tolerance."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ..compare import ComparisonReport, compare_images, diff_heatmap, load_image
from ..fileio import atomic_outputs
from ._args import whole_number
from ._output import RULE_FILES, check_new_files, exit_status_help


HELP = "compare two images pixel by pixel (exact statistics and the CTS tolerance test)"

DESCRIPTION = f"""\
Compare images A and B (PNG or .npy uint8 frames, the same size) pixel by pixel.

Prints: pixels equal, the largest difference per channel (R G B), a histogram of
each pixel's largest channel difference (in bins 0, 1, 2, 3-4, 5-8, ... 129-255),
the pixels over the threshold, the PSNR (dB over all channels, peak 255), and the
result of the Khronos CTS test (dEQP's threshold with position deviation):

  a pixel of A passes if some pixel of B at most D pixels away in x and in y
  (the window clipped at the border) differs by at most T on every channel;
  the same for B against A; a position fails if either image's pixel fails.

With --deviation 0 this is the plain per-pixel test |A - B| <= T. A difference
equal to T passes. Alpha channels are ignored; a grayscale image counts as
three equal channels.

--heatmap OUT.png writes a diff heat-map (black = equal; a logarithmic purple ->
red -> yellow ramp for differences 1..255, so 1 is visible); --json OUT.json writes
the statistics as JSON (--json - prints them to stdout instead of the summary). Without them nothing is written: compare only prints, so
it can run again and again in one folder (as ImageMagick's compare and pixelmatch
write a diff only where it is named).

{RULE_FILES}

examples:
  softraster compare reference.png mine.png
  softraster compare reference.png mine.png -t 1 -d 1 --heatmap diff.png --json diff.json

{exit_status_help(
    ok="the images agree within --threshold and --deviation",
    failed="they do not",
    bad_input="a missing or unreadable file, images of different sizes, a wrong dtype or shape",
    exists="--heatmap or --json names a file that exists and --force was not given",
)}
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("a", metavar="A", type=Path, help="first image (e.g. the reference): .png or .npy")
    parser.add_argument("b", metavar="B", type=Path, help="second image (e.g. the GPU's frame): .png or .npy")
    parser.add_argument("--threshold", "-t", metavar="T", type=whole_number(0, 255), default=0,
                        help="largest accepted difference per channel, 0-255 (default 0: exact)")  # fmt: skip
    parser.add_argument("--deviation", "-d", metavar="D", type=whole_number(0), default=0,
                        help="how many pixels away a matching pixel may be (default 0)")  # fmt: skip
    parser.add_argument("--heatmap", metavar="OUT.png", type=Path, help="write a diff heat-map PNG here (default: none)")
    parser.add_argument("--json", metavar="OUT.json", type=Path,
                        help="write the statistics as JSON here; '-': print them instead of the summary (default: none)")
    parser.add_argument("--force", "-f", action="store_true", help="replace --heatmap / --json files that exist")


# histogram bins shown in the summary: exact for 0..2, then powers of two
_BUCKETS = [(0, 0), (1, 1), (2, 2), (3, 4), (5, 8), (9, 16), (17, 32), (33, 64), (65, 128), (129, 255)]


def format_summary(report: ComparisonReport, name_a: str, name_b: str) -> str:
    """The few lines ``softraster compare`` prints."""
    r = report
    bins = []
    for lo, hi in _BUCKETS:
        n = sum(r.histogram[lo : hi + 1])
        if n:
            bins.append(f"{lo if lo == hi else f'{lo}-{hi}'}: {n}")
    psnr = "inf (identical)" if math.isinf(r.psnr) else f"{r.psnr:.2f} dB"
    verdict = "PASS" if r.passed else f"FAIL, failing pixels {r.cts_failed_pixels}"
    return "\n".join([
        f"A: {name_a}  B: {name_b}  ({r.width}x{r.height}, {r.pixels} pixels)",
        f"pixels equal:       {r.pixels_equal} ({100.0 * r.pixels_equal / r.pixels:.3f} %)",
        "max diff R G B:     {} {} {}".format(*r.max_diff),
        f"max-diff histogram: {'  '.join(bins)}",
        f"over threshold {r.threshold}:   {r.count_over_threshold} pixels",
        f"PSNR:               {psnr}",
        f"CTS threshold {r.threshold}, deviation {r.deviation}: {verdict}"
        + ("" if r.passed else f" (of A unmatched {r.cts_failed_a}, of B unmatched {r.cts_failed_b})"),
    ])  # fmt: skip


def run(args) -> int:
    to_stdout = args.json is not None and str(args.json) == "-"  # JSON instead of the summary, as explain --json
    json_file = None if to_stdout else args.json
    outputs = [(p, what) for p, what in ((args.heatmap, "heat-map (--heatmap)"), (json_file, "JSON report (--json)"))
               if p is not None]
    check_new_files(outputs, args.force)  # before any work: nothing is written when one is refused

    a = load_image(args.a)
    b = load_image(args.b)
    report = compare_images(a, b, threshold=args.threshold, deviation=args.deviation)

    written = []
    with atomic_outputs([path for path, _ in outputs], overwrite=args.force) as temps:  # all or none
        for tmp, (path, what) in zip(temps, outputs):
            if path is args.heatmap:
                from PIL import Image

                Image.fromarray(diff_heatmap(a, b)).save(tmp, format="PNG")
            else:
                tmp.write_text(report.to_json(a=str(args.a), b=str(args.b)) + "\n", encoding="utf-8")
            written.append(str(path))

    if to_stdout:
        print(report.to_json(a=str(args.a), b=str(args.b)))
    else:
        print(format_summary(report, str(args.a), str(args.b)))
    if written:
        print("wrote " + ", ".join(written), file=sys.stderr if to_stdout else sys.stdout)
    return 0 if report.ok else 1
