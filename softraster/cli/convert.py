"""``softraster convert IN.ply OUT.comp3811bin``: make a course mesh from a PLY file."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..formats.comp3811bin import save_comp3811bin
from ..formats.convert import CACHE_SIZES, NORMAL_MODES, ConvertOptions, convert_ply
from ..wording import plural
from ._output import RULE_FILES, check_new_files, exit_status_help

HELP = "convert a PLY mesh to .comp3811bin (centre, scale, rotate, normals, cache order)"
DESCRIPTION = f"""\
Convert a PLY mesh (vertex x, y, z; faces as index lists, polygons split into fans;
optional nx, ny, nz and red, green, blue) into the course's .comp3811bin format.

Steps, in this order, in float64 (stored as float32): drop vertices no face uses;
--center; --scale-to; rotate about x, then y, then z; normals; colour; --optimize.

The Armadillo asset (docs/SCENES.md) is built, in a checkout, from data/armadillo.ply
(data/SOURCES.md: where it comes from, and its terms) with:
  softraster convert data/armadillo.ply assets/Armadillo.comp3811bin \\
      --center --scale-to 2 --rotate-y 180 --normals area --color 0.8 0.8 0.8 --optimize --force

Prints vertex and triangle counts and the average cache miss ratio (misses per triangle,
FIFO caches of 16 and 32 entries) before and after reordering.

{RULE_FILES}

{exit_status_help(
    ok="converted and written",
    bad_input="not a PLY, a malformed PLY, a missing file, an unwritable OUT",
    exists="OUT exists and --force was not given",
)}
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", type=Path, metavar="IN.ply", help="the PLY file to read")
    parser.add_argument("output", type=Path, metavar="OUT.comp3811bin", help="the file to write")
    parser.add_argument("--center", action="store_true", help="move the bounding-box centre to the origin")
    parser.add_argument(
        "--scale-to", type=float, metavar="EXTENT", help="scale uniformly so the largest bounding-box extent is EXTENT"
    )
    for axis in "xyz":
        parser.add_argument(
            f"--rotate-{axis}", type=float, default=0.0, metavar="DEGREES", help=f"rotate about {axis} (after scaling)"
        )
    parser.add_argument(
        "--color", type=float, nargs=3, metavar=("R", "G", "B"), help="uniform colour (default: the file's, else 1 1 1)"
    )
    parser.add_argument(
        "--normals",
        choices=NORMAL_MODES,
        help="area: area-weighted vertex normals of the transformed faces; file: the file's, "
        "transformed (default: file if it has normals, else area)",
    )
    parser.add_argument(
        "--optimize",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="reorder triangles and vertices for the vertex caches with meshoptimizer (default: keep the file's order)",
    )
    parser.add_argument("--force", "-f", action="store_true", help="replace OUT if it exists")


def run(args: argparse.Namespace) -> int:
    if args.input.suffix.lower() != ".ply":
        raise ValueError(f"{args.input}: only PLY input is supported (got suffix {args.input.suffix!r})")
    check_new_files([(args.output, "mesh (OUT)")], args.force)  # before the (slow) conversion
    options = ConvertOptions(
        center=args.center,
        scale_to=args.scale_to,
        rotate_deg=(args.rotate_x, args.rotate_y, args.rotate_z),
        color=None if args.color is None else tuple(args.color),
        normals=args.normals,
        optimize=args.optimize,
    )
    mesh, report = convert_ply(args.input, options)
    save_comp3811bin(args.output, mesh, overwrite=args.force)

    print(f"{args.input} -> {args.output}")
    dropped = f" ({plural(report.dropped_vertices, 'unused vertex', 'unused vertices')} dropped)" if report.dropped_vertices else ""
    print(f"  {plural(report.vertices, 'vertex', 'vertices')}{dropped}, {plural(report.triangles, 'triangle')}, "
          f"{plural(3 * report.triangles, 'soup vertex', 'soup vertices')}")
    print(f"  normals: {report.normals}, colours: {report.colors}")
    for k in CACHE_SIZES:
        line = f"  ACMR (FIFO {k}): {report.acmr_before[k]:.3f}"
        if report.acmr_after is not None:
            line += f" before, {report.acmr_after[k]:.3f} after reordering"
        print(line)
    return 0
