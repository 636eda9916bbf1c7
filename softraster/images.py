"""Image outputs: PNG files written atomically, contact sheets, depth as a viewable picture.

Every image here is ``arr[y, x]`` with row 0 at the top, ``uint8``: ``(H, W, 3)`` RGB or
``(H, W)`` grayscale.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .fileio import atomic_output

#: Grey of the farthest covered pixel in :func:`depth_to_png` (the nearest is 255, uncovered 0),
#: so the far end of an object stays distinguishable from the background.
DEPTH_FAR_GREY = 48


def _check_image(image, who: str) -> np.ndarray:
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise ValueError(f"{who}: expected a uint8 image, got dtype {a.dtype}")
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)) or 0 in a.shape[:2]:
        raise ValueError(f"{who}: expected shape (H, W, 3) or (H, W) with H, W >= 1, got {a.shape}")
    return np.ascontiguousarray(a)


def save_png(path, image, overwrite: bool = False) -> Path:
    """Write ``image`` [(H, W, 3) or (H, W) uint8] to ``path`` as PNG, atomically.

    Raises ``FileExistsError`` (before writing anything) if ``path`` exists and ``overwrite``
    is false; ``ValueError`` for a wrong dtype or shape. On failure ``path`` is untouched.
    Returns ``path`` as a ``Path``.
    """
    from PIL import Image

    a = _check_image(image, f"save_png({path})")
    path = Path(path)
    with atomic_output(path, overwrite=overwrite) as tmp:
        Image.fromarray(a).save(tmp, format="PNG")
    return path


def depth_to_png(depth, covered) -> np.ndarray:
    """A window-depth buffer as a grayscale picture: near is bright.

    Parameters
    ----------
    depth : (H, W) float
        Window depth in [0, 1] (``Frame.depth``).
    covered : (H, W) bool
        Pixels some triangle wrote (``Frame.covered``).

    Returns
    -------
    (H, W) uint8
        Linear in window depth, normalised over the covered pixels only: the nearest covered
        depth is 255, the farthest :data:`DEPTH_FAR_GREY`; uncovered pixels are 0. (Window depth
        crowds towards 1 under a perspective projection; normalising over what is covered
        stretches the object's own range over the grey scale.) All covered pixels at one depth
        give 255; nothing covered gives an all-black image.
    """
    d = np.asarray(depth, dtype=np.float64)
    cov = np.asarray(covered, dtype=bool)
    if d.ndim != 2 or cov.shape != d.shape:
        raise ValueError(f"depth_to_png: expected depth (H, W) and covered of the same shape, got {d.shape} and {cov.shape}")
    out = np.zeros(d.shape, dtype=np.uint8)
    if not cov.any():
        return out
    near, far = float(d[cov].min()), float(d[cov].max())
    if far > near:
        t = (far - d[cov]) / (far - near)  # 1 at the nearest, 0 at the farthest
        out[cov] = np.rint(DEPTH_FAR_GREY + t * (255 - DEPTH_FAR_GREY)).astype(np.uint8)
    else:
        out[cov] = 255
    return out


def contact_sheet(images, rows: int = 1, labels=None, gap: int = 4, background=(0, 0, 0), label_color=(230, 230, 230)) -> np.ndarray:
    """Lay images out in a grid, each under a small label.

    Parameters
    ----------
    images : sequence of (H, W, 3) or (H, W) uint8
        Filled into the grid row by row, left to right; sizes may differ (each cell is as
        large as the largest image; images sit at a cell's top left).
    rows : int
        Number of rows; the number of columns is ``ceil(len(images) / rows)``.
    labels : sequence of str or None
        One per image, drawn in a strip above it (Pillow's default font; clipped to the
        cell). ``None``: no label strips.
    gap : int
        Pixels between cells and around the sheet.

    Returns
    -------
    (H', W', 3) uint8
    """
    from PIL import Image, ImageDraw, ImageFont

    imgs = [_check_image(im, f"contact_sheet: image {i}") for i, im in enumerate(images)]
    if not imgs:
        raise ValueError("contact_sheet: no images")
    if isinstance(rows, bool) or not isinstance(rows, (int, np.integer)) or not 1 <= rows <= len(imgs):
        raise ValueError(f"contact_sheet: rows must be an integer in 1..{len(imgs)}, got {rows!r}")
    if labels is not None and len(labels) != len(imgs):
        raise ValueError(f"contact_sheet: {len(labels)} labels for {len(imgs)} images")
    cols = math.ceil(len(imgs) / rows)
    cell_h = max(im.shape[0] for im in imgs)
    cell_w = max(im.shape[1] for im in imgs)
    font = ImageFont.load_default() if labels is not None else None
    strip = 0
    if labels is not None:
        top, bottom = font.getbbox("Ag")[1::2]
        strip = int(bottom - min(top, 0)) + 4
    sheet_w = gap + cols * (cell_w + gap)
    sheet_h = gap + rows * (strip + cell_h + gap)
    sheet = Image.new("RGB", (sheet_w, sheet_h), tuple(background))
    for k, im in enumerate(imgs):
        r, c = divmod(k, cols)
        x0, y0 = gap + c * (cell_w + gap), gap + r * (strip + cell_h + gap)
        rgb = im if im.ndim == 3 else np.repeat(im[:, :, None], 3, axis=2)
        sheet.paste(Image.fromarray(rgb), (x0, y0 + strip))
        if labels is not None:
            # draw on a cell-sized canvas so a long label is clipped at the cell's edge
            canvas = Image.new("RGB", (cell_w, strip), tuple(background))
            ImageDraw.Draw(canvas).text((2, 1), str(labels[k]), fill=tuple(label_color), font=font)
            sheet.paste(canvas, (x0, y0))
    return np.asarray(sheet, dtype=np.uint8).copy()
