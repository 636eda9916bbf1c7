"""The reference images in ``reference_images/``: every figure view, and a sheet per figure.

``softraster refimages --check [DIR]``  re-render every view and compare bit for bit
``softraster refimages --write [DIR]``  regenerate them (the one explicit command)

(``python -m softraster.refimages`` is the same command.) The view PNGs (``fig2-top.png``,
...) are what the tests guard; the sheets (``fig2-sheet.png``, ...) lay the views out as the
exercise's figures do, for people, at the size ``softraster render fig2 -o ...`` writes
them, so the two compare equal.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from .compare import load_image
from .figures import FIGURES, SHEETS, figure_scene
from .render import render

#: ``reference_images/`` of a source checkout (absent from an installed wheel: see :func:`checkout_dir`)
DEFAULT_DIR = Path(__file__).resolve().parent.parent / "reference_images"


def checkout_dir() -> Path | None:
    """The checkout's ``reference_images/`` when softraster runs from a source checkout, else None."""
    root = DEFAULT_DIR.parent
    if (root / "pyproject.toml").is_file() and DEFAULT_DIR.is_dir():
        return DEFAULT_DIR
    return None


def view_path(folder: Path, name: str) -> Path:
    return Path(folder) / f"{name}.png"


def render_view(name: str, backend: str = "numpy") -> np.ndarray:
    """``(720, 1280, 3) uint8`` colour of one figure view."""
    return render(figure_scene(name), backend).color


def sheet_image(views: dict, sheet: str) -> np.ndarray:
    """The contact sheet of figure ``sheet`` from ``{view name: (H, W, 3) uint8}``, as ``render`` lays it out."""
    from .images import contact_sheet

    rows = SHEETS[sheet]
    names = [n for row in rows for n in row]
    return contact_sheet([views[n] for n in names], rows=len(rows), labels=names)


def write_all(folder: Path, backend: str = "numpy", log=print, names=None) -> list[Path]:
    """Render the views ``names`` (default: all) into ``folder``, and the sheet of every figure
    whose views are all among them; replaces those files on purpose. Returns the paths written."""
    from .images import save_png

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    views, written = {}, []
    for name in names or FIGURES:
        t = time.perf_counter()
        views[name] = render_view(name, backend)
        save_png(view_path(folder, name), views[name], overwrite=True)
        written.append(view_path(folder, name))
        log(f"{name}: {time.perf_counter() - t:.1f} s")
    for sheet, rows in SHEETS.items():
        if all(n in views for row in rows for n in row):
            path = folder / f"{sheet}-sheet.png"
            save_png(path, sheet_image(views, sheet), overwrite=True)
            written.append(path)
    return written


def check_all(folder: Path, backend: str = "numpy", log=print, names=None) -> list[str]:
    """Names of the views (``names``, default all) whose fresh render differs from (or is missing in) ``folder``."""
    bad = []
    for name in names or FIGURES:
        path = view_path(folder, name)
        if not path.exists():
            log(f"{name}: missing {path}")
            bad.append(name)
            continue
        fresh, stored = render_view(name, backend), load_image(path)
        if fresh.shape != stored.shape or not np.array_equal(fresh, stored):
            n = int(np.any(fresh != stored, axis=2).sum()) if fresh.shape == stored.shape else -1
            log(f"{name}: DIFFERS ({n} pixels)" if n >= 0 else f"{name}: DIFFERS (size {stored.shape[1]}x{stored.shape[0]})")
            bad.append(name)
        else:
            log(f"{name}: identical")
    return bad


if __name__ == "__main__":
    from .cli import main

    sys.exit(main(["refimages", *sys.argv[1:]]))
