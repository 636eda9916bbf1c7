"""The reference images in ``reference_images/``: every figure view, and a sheet per figure.

``python -m softraster.refimages``          re-render every view and compare bit for bit
``python -m softraster.refimages --write``  regenerate them (the one explicit command)

The view PNGs (``fig2-top.png``, ...) are what the tests guard; the sheets
(``fig2-sheet.png``, ...) lay the views out as the exercise's figures do, for people.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from .compare import load_image
from .figures import FIGURES, SHEETS, figure_scene
from .render import render

DEFAULT_DIR = Path(__file__).resolve().parent.parent / "reference_images"


def view_path(folder: Path, name: str) -> Path:
    return Path(folder) / f"{name}.png"


def render_view(name: str, backend: str = "numpy") -> np.ndarray:
    """``(720, 1280, 3) uint8`` colour of one figure view."""
    return render(figure_scene(name), backend).color


def write_all(folder: Path, backend: str = "numpy", log=print) -> None:
    """Render every view into ``folder`` and lay out the sheets (overwrites on purpose)."""
    from .images import contact_sheet, save_png

    folder.mkdir(parents=True, exist_ok=True)
    views = {}
    for name in FIGURES:
        t = time.perf_counter()
        views[name] = render_view(name, backend)
        save_png(view_path(folder, name), views[name], overwrite=True)
        log(f"{name}: {time.perf_counter() - t:.1f} s")
    for sheet, rows in SHEETS.items():
        names = [n for row in rows for n in row]
        small = [v[::2, ::2] for v in (views[n] for n in names)]  # half size keeps the README light
        save_png(Path(folder) / f"{sheet}-sheet.png", contact_sheet(small, rows=len(rows), labels=names), overwrite=True)


def check_all(folder: Path, backend: str = "numpy", log=print) -> list[str]:
    """Names of the views whose fresh render differs from (or is missing in) ``folder``."""
    bad = []
    for name in FIGURES:
        path = view_path(folder, name)
        if not path.exists():
            log(f"{name}: missing {path}")
            bad.append(name)
            continue
        fresh, stored = render_view(name, backend), load_image(path)
        if fresh.shape != stored.shape or not np.array_equal(fresh, stored):
            n = int(np.any(fresh != stored, axis=2).sum()) if fresh.shape == stored.shape else -1
            log(f"{name}: DIFFERS ({n} pixels)")
            bad.append(name)
        else:
            log(f"{name}: identical")
    return bad


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m softraster.refimages", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--write", action="store_true", help="regenerate the images (otherwise: check them)")
    parser.add_argument("--dir", type=Path, default=DEFAULT_DIR, help="folder (default: the checkout's reference_images/)")
    parser.add_argument("--backend", default="numpy", choices=("numpy", "numba"),
                        help="numba gives the same bits, faster (default: numpy, the definition)")
    args = parser.parse_args(argv)
    if args.write:
        write_all(args.dir, args.backend)
        return 0
    return 1 if check_all(args.dir, args.backend) else 0


if __name__ == "__main__":
    sys.exit(main())
