"""``softraster refimages --check DIR | --write DIR``: the figures as the reference renders them."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..figures import FIGURES
from ..wording import plural
from ._output import exit_status_help

HELP = "check (or regenerate) a folder of reference images of every figure view, bit for bit"

DESCRIPTION = f"""\
--check DIR re-renders every figure view (or the VIEWs named) and compares each with
DIR/VIEW.png bit for bit; it writes nothing. --write DIR renders them into DIR (made
if missing), replacing DIR/VIEW.png and, for every figure whose views are all rendered,
DIR/FIG-sheet.png (the sheet at the size 'softraster render FIG' writes, so the two
compare equal); nothing else in DIR is touched.

DIR may be left out only in a source checkout, where it is the checkout's
reference_images/ (the images the tests guard); an installed softraster has none,
so name a folder. Rendering all views takes seconds with numpy (the definition),
most of it figure 4; --backend numba gives the same bits.

examples:
  softraster refimages --check                    # in a checkout: reference_images/
  softraster refimages --write my-refs
  softraster refimages --check my-refs fig2-top fig2-bottom

outputs: only --write writes, and only the PNGs named above; it replaces them on purpose
(that is what --write asks for), atomically.

{exit_status_help(
    ok="every view identical (--check), or written (--write)",
    failed="--check: some view differs from, or is missing in, DIR",
    bad_input="unknown view, no DIR outside a checkout, DIR not a folder",
)}
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--check", nargs="?", const="", type=str, metavar="DIR",
                        help="compare DIR's images with fresh renders (DIR: the checkout's reference_images/)")
    action.add_argument("--write", nargs="?", const="", type=str, metavar="DIR",
                        help="render the images into DIR (DIR: the checkout's reference_images/)")
    parser.add_argument("views", nargs="*", metavar="VIEW", help="only these figure views (default: all)")
    parser.add_argument("--backend", default="numpy", choices=("numpy", "numba"),
                        help="numba gives the same bits, faster (default: numpy, the definition)")


def run(args) -> int:
    from .. import refimages

    unknown = [v for v in args.views if v not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure view {unknown[0]!r}; 'softraster scenes --names' lists them")
    given = args.check if args.check is not None else args.write
    if given:
        folder = Path(given)
    else:
        folder = refimages.checkout_dir()
        if folder is None:
            option = "--check" if args.check is not None else "--write"
            raise ValueError(f"{option} needs a folder here: the default, reference_images/, exists only in a "
                             f"source checkout of softraster; run 'softraster refimages {option} DIR'")
    if folder.exists() and not folder.is_dir():
        raise NotADirectoryError(f"{folder} is not a folder")
    names = args.views or None
    if args.write is not None:
        written = refimages.write_all(folder, args.backend, names=names)
        print(f"wrote {plural(len(written), 'image')} into {folder}")
        return 0
    if not folder.is_dir():
        raise FileNotFoundError(f"folder {folder} does not exist")
    bad = refimages.check_all(folder, args.backend, names=names)
    total = len(names or FIGURES)
    print(f"{total - len(bad):,} of {plural(total, 'view')} identical" + (f"; differ or missing: {', '.join(bad)}" if bad else ""))
    return 1 if bad else 0
