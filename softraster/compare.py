"""Comparing two 8-bit colour images: exact statistics and the Khronos CTS tolerance test.

A GPU's frame and the reference's frame may legitimately differ (``docs/PIPELINE.md``,
"Where two correct implementations may differ"): an edge moved by a sub-pixel step flips
pixels along it, and rounding moves colours by 1. So besides plain statistics (equal pixels,
per-channel maximum difference, a histogram, PSNR) this module implements the test the
OpenGL conformance suite (dEQP, ``tcu::intThresholdPositionDeviationCompare``) uses for
rasterised images: a pixel passes when a pixel of the *other* image, at most ``deviation``
pixels away in x and in y, is within ``threshold`` on every channel, and this is checked in
both directions.

Images are ``img[y, x]``, row 0 at the top, ``(H, W, 3) uint8`` sRGB. Other shapes are
normalised by :func:`as_rgb8`: an alpha channel is dropped (the comparison is of colour; GL
read-backs often carry an alpha of 255 that a PNG writer may or may not keep), and a
grayscale image is broadcast to three equal channels, as Pillow converts ``L`` to ``RGB``.
"""

from __future__ import annotations

import functools
import math
import operator
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ImageFormatError, LimitError
from .fileio import open_input
from .scene import MAX_PIXELS

# Pillow modes that convert to RGB without losing or rescaling anything. 16-bit and float
# modes ("I;16", "I", "F") are refused: Pillow clips them to 8 bits rather than scaling.
_PIL_MODES_8BIT = {"1", "L", "LA", "La", "P", "PA", "RGB", "RGBA", "RGBa", "RGBX"}


def as_rgb8(img, name: str = "image") -> np.ndarray:
    """Return ``img`` as an ``(H, W, 3) uint8`` array, or raise ``ValueError`` naming it.

    Parameters
    ----------
    img : (H, W, 3) or (H, W, 4) or (H, W) or (H, W, 1) uint8 array-like
        ``(H, W, 4)`` loses its alpha channel; ``(H, W)`` and ``(H, W, 1)`` (grayscale)
        are repeated into three equal channels.
    name : str
        What to call the image in an error message (a file name, ``"A"``).

    Returns
    -------
    (H, W, 3) uint8 ndarray
        A view of ``img`` where possible, never a modified copy of the caller's data.
    """
    arr = np.asarray(img)
    if arr.dtype != np.uint8:
        raise ImageFormatError(f"{name}: expected uint8 pixels, got dtype {arr.dtype} with shape {arr.shape}")
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[2] not in (1, 3, 4):
        raise ImageFormatError(f"{name}: expected shape (H, W, 3), (H, W, 4) or (H, W), got {arr.shape} (dtype uint8)")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ImageFormatError(f"{name}: empty image, shape {arr.shape}")
    if arr.shape[2] == 1:
        return np.broadcast_to(arr, arr.shape[:2] + (3,))
    return arr[:, :, :3]


def load_image(path, alpha: bool = False) -> np.ndarray:
    """Read an image file as ``(H, W, 3) uint8`` sRGB, row 0 at the top.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.npy`` file holding a uint8 array of a shape :func:`as_rgb8` accepts (a
        softraster frame saved with ``np.save``), or any 8-bit image Pillow reads (PNG,
        with or without alpha, grayscale or palette). Alpha is dropped, not composited.
        At most :data:`~softraster.scene.MAX_PIXELS` pixels (the largest frame softraster
        renders), checked from the file's header before anything is decoded.
    alpha : bool
        Keep an alpha channel the file has (a transparent palette entry counts): the
        result is then ``(H, W, 4)`` for such a file, ``(H, W, 3)`` for the others.

    Returns
    -------
    (H, W, 3) uint8 ndarray (``(H, W, 4)`` with ``alpha`` for a file with alpha)

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    ImageFormatError
        The file is not a readable image, holds the wrong dtype or shape, or is not 8 bits
        per channel (a 16-bit PNG is refused, not read as its high bytes); the message
        names the file and the mode.
    LimitError
        More than ``MAX_PIXELS`` pixels (a decompression bomb is refused before decoding).
    PathError
        Not a regular file (a FIFO, a folder), or a path no file can have.
    """
    return load_image_and_format(path, alpha)[0]


def load_image_and_format(path, alpha: bool = False) -> tuple[np.ndarray, str | None]:
    """:func:`load_image`, and from the same read the file's format: Pillow's name for it
    (``"PNG"``, ``"JPEG"``, ...) or ``"NPY"``. Same parameters, checks and errors."""
    path = Path(path)
    with open_input(path, "image") as f:
        if path.suffix.lower() == ".npy":
            arr = _read_npy(path, f)
            rgb = as_rgb8(arr, name=str(path))  # its checks (shape, empty) hold where alpha is kept too
            return np.ascontiguousarray(arr if alpha and arr.shape[2:] == (4,) else rgb), "NPY"
        return _read_picture(path, f, alpha)


def decode_image(data: bytes, name: str, alpha: bool = False) -> np.ndarray:
    """The bytes of a picture file (PNG, or anything else Pillow reads) as :func:`load_image`
    reads the file: the same checks (8 bits per channel, at most ``MAX_PIXELS``, checked
    before decoding) and the same errors, ``name`` in their messages."""
    import io

    return _read_picture(name, io.BytesIO(data), alpha)[0]


def _check_pixels(path: Path, width: int, height: int) -> None:
    if width * height > MAX_PIXELS:
        raise LimitError(f"{path}: {width} x {height} is {width * height:,} pixels, more than the {MAX_PIXELS:,} softraster reads")


def _read_npy(path: Path, f) -> np.ndarray:
    """A ``.npy`` file's array, its header checked (dtype, size, length) before it is read."""
    fmt = np.lib.format
    try:
        version = fmt.read_magic(f)
        if version not in _NPY_HEADER_READERS:
            raise ValueError(f"unsupported .npy format version {version[0]}.{version[1]}")
        shape, fortran, dtype = _NPY_HEADER_READERS[version](f)  # headers of at most 10,000 bytes
    except Exception as exc:  # numpy parses the header as Python literals: tokenize, ast, ... errors
        raise ImageFormatError(f"{path}: not a readable .npy file ({type(exc).__name__}: {exc})") from None
    if dtype != np.uint8:
        raise ImageFormatError(f"{path}: expected uint8 pixels, got dtype {dtype} with shape {shape}")
    if len(shape) in (2, 3):
        _check_pixels(path, shape[1], shape[0])
    count = math.prod(shape)
    if count > 4 * MAX_PIXELS:
        raise LimitError(f"{path}: shape {shape}: more than {4 * MAX_PIXELS:,} values")
    data = f.read(count + 1)
    if len(data) < count:
        raise ImageFormatError(f"{path}: truncated: shape {shape} needs {count} bytes of data, the file has {len(data)}")
    return np.frombuffer(data, np.uint8, count).reshape(shape, order="F" if fortran else "C")


_NPY_HEADER_READERS = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}


# PNG colour types (IHDR byte 25) and their channel names, to name the mode of a refused file
_PNG_COLOR_TYPES = {0: "grayscale", 2: "RGB", 3: "palette", 4: "grayscale + alpha", 6: "RGBA"}


def _png_header(path: Path, head: bytes) -> None:
    """Refuse a PNG whose IHDR says it is not 8 bits per channel, or has too many pixels."""
    width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    depth, color_type = head[24], head[25]
    _check_pixels(path, width, height)
    # palette entries are 8-bit RGB whatever the index depth; everything else must be 8 bits
    if depth != 8 and color_type != 3:
        kind = _PNG_COLOR_TYPES.get(color_type, f"colour type {color_type}")
        raise ImageFormatError(
            f"{path}: a {depth}-bit {kind} PNG is not 8 bits per channel; "
            "save it as an 8-bit RGB, RGBA, grayscale or palette PNG"
        )


def _read_picture(path: Path, f, alpha: bool = False) -> tuple[np.ndarray, str | None]:
    """The picture's pixels (as :func:`load_image` returns them) and Pillow's name of its format."""

    def pixels(im):
        if alpha and ("A" in im.getbands() or "transparency" in im.info):
            return np.asarray(im.convert("RGBA"), dtype=np.uint8), im.format
        rgb = np.asarray(im if im.mode == "RGB" else im.convert("RGB"), dtype=np.uint8)
        return as_rgb8(rgb, name=str(path)), im.format

    return _with_picture(path, f, pixels)


def picture_size(data: bytes, name: str) -> tuple[int, int]:
    """``(width, height)`` of the bytes of a picture file, from its header alone: the checks of
    :func:`decode_image` that need no pixels (8 bits per channel, at most ``MAX_PIXELS``) and
    their errors. Corrupt pixel data is found only by decoding them."""
    import io

    return _with_picture(name, io.BytesIO(data), lambda im: im.size)


def _with_picture(path: Path, f, use):
    """``use(im)`` of the Pillow image in file object ``f`` once its header passed the checks;
    Pillow's errors (also those ``use`` meets decoding) raised as softraster's."""
    from PIL import Image, UnidentifiedImageError  # Pillow only when a picture is read

    head = f.read(26)
    f.seek(0)
    if len(head) == 26 and head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        _png_header(path, head)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # DecompressionBombWarning and friends: refused below
            with Image.open(f) as im:
                _check_pixels(path, *im.size)
                if im.mode not in _PIL_MODES_8BIT:
                    raise ImageFormatError(
                        f"{path}: image mode {im.mode!r} is not 8 bits per channel; "
                        "expected an 8-bit RGB, RGBA, grayscale or palette image"
                    )
                return use(im)
    except UnidentifiedImageError:
        raise ImageFormatError(f"{path}: not an image file Pillow can read") from None
    except Image.DecompressionBombError as exc:
        raise LimitError(f"{path}: {exc}") from None
    except (OSError, SyntaxError, ValueError, EOFError, struct.error, IndexError, TypeError) as exc:
        if isinstance(exc, (ImageFormatError, LimitError)):
            raise
        # Pillow reports a truncated or corrupt file as OSError, SyntaxError, ValueError...
        raise ImageFormatError(f"{path}: cannot decode image ({type(exc).__name__}: {exc})") from None


def _size(img: np.ndarray) -> str:
    return f"{img.shape[1]}x{img.shape[0]}"


def _check_pair(a, b):
    a = as_rgb8(a, "A")
    b = as_rgb8(b, "B")
    if a.shape != b.shape:
        raise ValueError(f"images differ in size: A is {_size(a)}, B is {_size(b)} (width x height)")
    return a, b


def _non_negative_int(value, what: str) -> int:
    try:
        n = operator.index(value)
    except TypeError:
        raise ValueError(f"{what} must be an integer, got {value!r}") from None
    if n < 0:
        raise ValueError(f"{what} must be >= 0, got {n}")
    return n


def max_channel_diff(a, b) -> np.ndarray:
    """Per-pixel largest absolute channel difference.

    Parameters
    ----------
    a, b : (H, W, 3) uint8 (or shapes :func:`as_rgb8` accepts), the same size

    Returns
    -------
    (H, W) uint8 ndarray
        ``max_c |a[y, x, c] - b[y, x, c]|``.
    """
    a, b = _check_pair(a, b)
    d = np.abs(a.astype(np.int16) - b.astype(np.int16)).astype(np.uint8)
    return np.maximum(np.maximum(d[..., 0], d[..., 1]), d[..., 2])  # (a reduction over 3 channels is slower)


def position_deviation_compare(a, b, threshold: int = 0, deviation: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The dEQP threshold-with-position-deviation test, both directions.

    A pixel ``a[y, x]`` is matched when some ``b[y + dy, x + dx]`` with
    ``|dy|, |dx| <= deviation`` (the window clipped at the image border, not wrapped or
    padded) has ``|a - b| <= threshold`` on every channel; likewise for pixels of ``b``
    against ``a``. dEQP fails a position when either image's pixel there is unmatched.
    Both directions matter: a one-pixel line present in ``b`` but missing in ``a`` leaves
    every pixel of ``a`` matched (each has a background neighbour in ``b``) and is only
    caught from ``b``'s side.

    Parameters
    ----------
    a, b : (H, W, 3) uint8 (or shapes :func:`as_rgb8` accepts), the same size
    threshold : int >= 0
        Largest accepted per-channel difference (a difference equal to it passes).
    deviation : int >= 0
        Chebyshev search radius in pixels; 0 compares each pixel with its own position only.
        Any size is allowed: a radius beyond the image is the whole image in that direction.

    Returns
    -------
    unmatched_a, unmatched_b : (H, W) bool ndarrays
        Pixels of ``a`` with no match in ``b``, and pixels of ``b`` with no match in ``a``.
        dEQP's failing pixels are ``unmatched_a | unmatched_b``.

    Notes
    -----
    dEQP searches each pixel's whole window, ``(2D + 1)**2`` comparisons a pixel. Here the
    answer is the same but most pixels are settled without a search: a pixel equal within
    ``threshold`` at its own position is matched; a pixel with a channel outside the range
    (minimum and maximum, less and plus ``threshold``) of the other image's window is
    unmatched, and those ranges are sliding-window minima and maxima computed separably in
    time independent of ``D`` (van Herk / Gil-Werman). Only the remaining pixels are searched,
    nearest offsets first, each until its first match.
    """
    a, b = _check_pair(a, b)
    threshold = _non_negative_int(threshold, "threshold")
    deviation = _non_negative_int(deviation, "deviation")
    h, w = a.shape[:2]
    # a radius beyond the image adds no candidates: clip it per axis
    ry, rx = min(deviation, h - 1), min(deviation, w - 1)
    a16, b16 = a.astype(np.int16), b.astype(np.int16)
    differs = ~(np.abs(a16 - b16) <= threshold).all(axis=2)  # at its own position: the same both ways
    rings = functools.cache(lambda: _ring_offsets(ry, rx))  # built once, and only if a search needs it
    return (_unmatched(a16, b16, threshold, ry, rx, differs, rings),
            _unmatched(b16, a16, threshold, ry, rx, differs, rings))


# comparisons per step of the sparse search (bounds its temporary arrays, about 10 MB)
_SEARCH_BATCH = 1 << 20
# rings of offsets every pending pixel tries before the search picks its cheaper way
_NEAR_RINGS = 3


def _ring_offsets(ry: int, rx: int) -> tuple[np.ndarray, np.ndarray]:
    """``(dy, dx)``: the window's offsets but ``(0, 0)``, ring by ring (Chebyshev distance 1, 2, ...)."""
    dy, dx = np.meshgrid(np.arange(-ry, ry + 1), np.arange(-rx, rx + 1), indexing="ij")
    dy, dx = dy.ravel(), dx.ravel()
    order = np.argsort(np.maximum(np.abs(dy), np.abs(dx)), kind="stable")[1:]
    return dy[order], dx[order]


def _shifted(h: int, w: int, oy: int, ox: int):
    """Slices ``(rows of p, cols of p, rows of p + o, cols of p + o)`` for offset ``o`` inside the image."""
    return (slice(max(0, -oy), h - max(0, oy)), slice(max(0, -ox), w - max(0, ox)),
            slice(max(0, oy), h + min(0, oy)), slice(max(0, ox), w + min(0, ox)))  # fmt: skip


def _unmatched(a16: np.ndarray, b16: np.ndarray, threshold: int, ry: int, rx: int, differs: np.ndarray,
               rings) -> np.ndarray:
    """``(H, W) bool``: pixels of ``a16`` with no pixel of ``b16`` within the window and threshold.

    ``a16, b16 : (H, W, 3) int16``; the window is ``ry`` rows and ``rx`` columns either way.
    ``differs : (H, W) bool``: ``a16`` and ``b16`` differ by more than ``threshold`` at the pixel
    itself. ``rings()``: :func:`_ring_offsets` ``(ry, rx)``.
    """
    h, w = a16.shape[:2]
    unmatched = differs
    if not (ry or rx) or not unmatched.any():
        return unmatched.copy()  # (each direction's answer its own array)
    lo = _window_extreme(_window_extreme(b16, ry, 0, np.minimum, 255), rx, 1, np.minimum, 255)
    hi = _window_extreme(_window_extreme(b16, ry, 0, np.maximum, 0), rx, 1, np.maximum, 0)
    searched = unmatched & ((a16 >= lo - threshold) & (a16 <= hi + threshold)).all(axis=2)
    pending = searched.copy()
    k, count = 0, int(pending.sum())
    if count * 16 > h * w:  # many pending: compare whole shifted images, nearest offsets first
        dy, dx = rings()
        while count * 16 > h * w and k < dy.size:
            ya, xa, yb, xb = _shifted(h, w, int(dy[k]), int(dx[k]))
            pending[ya, xa] &= ~(np.abs(a16[ya, xa] - b16[yb, xb]) <= threshold).all(axis=2)
            k, count = k + 1, int(pending.sum())
    # few pending: only they are searched; first the nearest rings, where most find their match,
    # then each the cheaper way: the remaining offsets, or the pixels of a similar colour
    ys, xs = np.nonzero(pending)
    near_y, near_x = _ring_offsets(min(ry, _NEAR_RINGS), min(rx, _NEAR_RINGS))
    if k < near_y.size:  # (the whole-image phase may have tried some, in another order within a ring)
        ys, xs = _scan_offsets(a16, b16, threshold, pending, ys, xs, near_y, near_x)
        k = near_y.size  # the first k offsets of _ring_offsets(ry, rx) are these, as a set
    offsets = (2 * ry + 1) * (2 * rx + 1) - 1
    if ys.size and k < offsets:
        counts, starts, lengths, order = _similar_counts(b16, a16[ys, xs], threshold)
        by_colour = counts <= offsets - k
        cy, cx = ys[by_colour], xs[by_colour]
        found = _match_by_colour(b16, cy, cx, a16[cy, cx], threshold, ry, rx, starts[by_colour], lengths[by_colour], order)
        pending[cy[found], cx[found]] = False
        if not by_colour.all():
            dy, dx = rings()  # the same nearest rings first: skip the k already tried
            _scan_offsets(a16, b16, threshold, pending, ys[~by_colour], xs[~by_colour], dy[k:], dx[k:])
    return unmatched & ~(searched & ~pending)  # a searched pixel no longer pending found its match


def _scan_offsets(a16, b16, threshold, pending, ys, xs, dy, dx):
    """Look for matches of the pixels ``(ys, xs)`` of ``a16`` at the offsets ``(dy, dx)`` in order;
    clear ``pending`` where found. Returns the pixels still unmatched."""
    h, w = a16.shape[:2]
    colours = a16[ys, xs]
    k = 0
    while ys.size and k < dy.size:
        n = max(1, _SEARCH_BATCH // ys.size)  # offsets this step, for every pending pixel
        yy, xx = ys + dy[k : k + n, None], xs + dx[k : k + n, None]  # (n, P)
        inside = (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w)
        near = b16[np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)]  # (n, P, 3)
        found = ((np.abs(near - colours) <= threshold).all(axis=2) & inside).any(axis=0)
        pending[ys[found], xs[found]] = False
        ys, xs, colours = ys[~found], xs[~found], colours[~found]
        k += n
    return ys, xs


def _colour_cells(c16: np.ndarray, threshold: int) -> np.ndarray:
    """Cell coordinates ``(..., 3) int64`` of colours in a grid of side ``threshold + 1``: a colour
    within ``threshold`` of another lies in the same cell or a neighbouring one on each channel."""
    return c16.astype(np.int64) // (threshold + 1)


def _similar_counts(b16: np.ndarray, colours: np.ndarray, threshold: int):
    """How many pixels of ``b16`` lie in the 27 colour cells around each of ``colours`` ``(P, 3)``.

    Returns ``(counts (P,), starts (P, 27), lengths (P, 27), order (N,))``: ``order`` sorts the
    pixels of ``b16`` (flat indices) by cell; cell ``j`` around colour ``p`` is
    ``order[starts[p, j] : starts[p, j] + lengths[p, j]]``.
    """
    side = 256 // (threshold + 1) + 2  # cells per channel, with room for the -1 / +1 neighbours
    cells = _colour_cells(b16.reshape(-1, 3), threshold) + 1
    key = (cells[:, 0] * side + cells[:, 1]) * side + cells[:, 2]
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    steps = np.array([(i, j, l) for i in (-1, 0, 1) for j in (-1, 0, 1) for l in (-1, 0, 1)])  # (27, 3)
    around = _colour_cells(colours, threshold)[:, None, :] + 1 + steps  # (P, 27, 3)
    near_key = (around[..., 0] * side + around[..., 1]) * side + around[..., 2]
    starts = np.searchsorted(sorted_key, near_key, side="left")
    lengths = np.searchsorted(sorted_key, near_key, side="right") - starts
    return lengths.sum(axis=1), starts, lengths, order


def _match_by_colour(b16, ys, xs, colours, threshold, ry, rx, starts, lengths, order) -> np.ndarray:
    """``(P,) bool``: some pixel of ``b16`` of a colour near ``colours[p]`` lies in ``p``'s window.

    Checks every pixel of ``b16`` in the 27 colour cells around each colour (``starts``,
    ``lengths``, ``order`` from :func:`_similar_counts`), in batches of bounded size.
    """
    w = b16.shape[1]
    found = np.zeros(ys.size, dtype=bool)
    flat_b = b16.reshape(-1, 3)
    cum = np.cumsum(lengths.sum(axis=1))
    first = 0
    while first < ys.size:
        done = int(cum[first - 1]) if first else 0
        last = max(first + 1, int(np.searchsorted(cum, done + _SEARCH_BATCH, side="right")))
        l, st = lengths[first:last].ravel(), starts[first:last].ravel()
        owner = np.repeat(np.repeat(np.arange(first, last), 27), l)
        # every index st_j, st_j + 1, ..., st_j + l_j - 1 of the pairs, flattened
        q = order[np.repeat(st - np.cumsum(l) + l, l) + np.arange(int(l.sum()))]
        qy, qx = q // w, q % w
        ok = ((np.abs(flat_b[q] - colours[owner]) <= threshold).all(axis=1)
              & (np.abs(qy - ys[owner]) <= ry) & (np.abs(qx - xs[owner]) <= rx))  # fmt: skip
        found[owner[ok]] = True
        first = last
    return found


def _window_extreme(x: np.ndarray, r: int, axis: int, op, neutral: int) -> np.ndarray:
    """``op`` (``np.minimum`` / ``np.maximum``) over ``[i - r, i + r]`` along ``axis``, clipped.

    van Herk / Gil-Werman: pad with ``neutral`` (no effect on ``op``), cut into blocks of the
    window's length ``k = 2r + 1``, and take running extremes forwards and backwards inside each
    block; any window spans at most two blocks, the suffix of one and the prefix of the next.
    Three passes over the data whatever ``r``.
    """
    if r == 0:
        return x
    if r <= 2:  # a short window: the extreme of a few shifted copies is cheaper
        out = x.copy()
        for o in range(1, r + 1):
            head, tail = [slice(None)] * x.ndim, [slice(None)] * x.ndim
            head[axis], tail[axis] = slice(None, -o), slice(o, None)
            out[tuple(head)] = op(out[tuple(head)], x[tuple(tail)])
            out[tuple(tail)] = op(out[tuple(tail)], x[tuple(head)])
        return out
    k, n = 2 * r + 1, x.shape[axis]
    x = np.moveaxis(x, axis, 0)
    m = -(-(n + 2 * r) // k) * k
    padded = np.full((m,) + x.shape[1:], neutral, dtype=x.dtype)
    padded[r : r + n] = x
    blocks = padded.reshape((m // k, k) + x.shape[1:])
    prefix = op.accumulate(blocks, axis=1).reshape(padded.shape)
    suffix = op.accumulate(blocks[:, ::-1], axis=1)[:, ::-1].reshape(padded.shape)
    # output i's window is padded[i : i + k]: the suffix from i, the prefix up to i + k - 1
    return np.moveaxis(op(suffix[:n], prefix[k - 1 : k - 1 + n]), 0, axis)


@dataclass(frozen=True)
class ComparisonReport:
    """What :func:`compare_images` found. All counts are pixels.

    Attributes
    ----------
    width, height, pixels : int
        Image size; ``pixels = width * height``.
    threshold, deviation : int
        The tolerance the verdict used.
    pixels_equal : int
        Pixels equal on all three channels.
    max_diff : (int, int, int)
        Largest absolute difference of R, G and B over the image.
    histogram : list of 256 int
        ``histogram[d]`` counts pixels whose largest channel difference is ``d``.
    count_over_threshold : int
        Pixels whose largest channel difference exceeds ``threshold`` (same position only).
    psnr : float
        Peak signal-to-noise ratio in dB over all channels, peak 255; ``inf`` when equal.
    cts_failed_a, cts_failed_b : int
        Pixels of A with no match in B within ``threshold`` and ``deviation``, and vice versa.
    cts_failed_pixels : int
        Positions failing in either direction (dEQP's failing-pixel count).
    passed : bool
        ``cts_failed_pixels == 0``: the images agree under ``threshold`` and ``deviation``.
    """

    width: int
    height: int
    pixels: int
    threshold: int
    deviation: int
    pixels_equal: int
    max_diff: tuple[int, int, int]
    histogram: list[int] = field(repr=False)
    count_over_threshold: int
    psnr: float
    cts_failed_a: int
    cts_failed_b: int
    cts_failed_pixels: int
    passed: bool

    @property
    def ok(self) -> bool:
        """The verdict (the CLI's exit code): ``passed``, i.e. within threshold and deviation."""
        return self.passed

    def to_dict(self) -> dict:
        """A JSON-ready dict: the histogram as its nonzero bins, PSNR ``None`` when infinite."""
        return {
            "width": self.width,
            "height": self.height,
            "pixels": self.pixels,
            "threshold": self.threshold,
            "deviation": self.deviation,
            "pixels_equal": self.pixels_equal,
            "max_diff": dict(zip("RGB", self.max_diff)),
            # keys are the difference (0..255) as a string, JSON keys being strings
            "histogram": {str(d): n for d, n in enumerate(self.histogram) if n},
            "count_over_threshold": self.count_over_threshold,
            "psnr_db": None if math.isinf(self.psnr) else self.psnr,
            "cts_failed_a": self.cts_failed_a,
            "cts_failed_b": self.cts_failed_b,
            "cts_failed_pixels": self.cts_failed_pixels,
            "passed": self.passed,
        }

    def to_json(self, indent: int | None = 2, **extra) -> str:
        """:meth:`to_dict` as strict JSON (no ``Infinity``), with ``extra`` keys first."""
        import json

        return json.dumps({**extra, **self.to_dict()}, indent=indent, allow_nan=False)


def compare_images(a, b, threshold: int = 0, deviation: int = 0) -> ComparisonReport:
    """Compare two images pixel by pixel; see :class:`ComparisonReport` for the fields.

    Parameters
    ----------
    a, b : (H, W, 3) uint8 (or shapes :func:`as_rgb8` accepts)
        The two images, the same size. The comparison is symmetric except that the
        report's ``cts_failed_a`` / ``cts_failed_b`` swap.
    threshold : int >= 0
        Largest accepted per-channel difference; equal to it passes.
    deviation : int >= 0
        How far (pixels, in x and in y) a matching pixel may be, for the CTS-style test.

    Returns
    -------
    ComparisonReport

    Raises
    ------
    ValueError
        Wrong dtype or shape, different sizes (the message gives both), bad threshold.
    """
    a, b = _check_pair(a, b)
    threshold = _non_negative_int(threshold, "threshold")
    deviation = _non_negative_int(deviation, "deviation")
    h, w = a.shape[:2]
    diff = np.abs(a.astype(np.int16) - b.astype(np.int16))  # (H, W, 3), 0..255
    diff_px = diff.max(axis=2)
    histogram = np.bincount(diff_px.ravel(), minlength=256)
    # squared error summed exactly in integers; float only for the final ratio
    sse = int((diff.astype(np.int64) ** 2).sum())
    mse = sse / diff.size
    psnr = math.inf if sse == 0 else 10.0 * math.log10(255.0**2 / mse)
    unmatched_a, unmatched_b = position_deviation_compare(a, b, threshold, deviation)
    failed = int((unmatched_a | unmatched_b).sum())
    return ComparisonReport(
        width=w,
        height=h,
        pixels=w * h,
        threshold=threshold,
        deviation=deviation,
        pixels_equal=int(histogram[0]),
        max_diff=tuple(int(m) for m in diff.max(axis=(0, 1))),
        histogram=[int(n) for n in histogram],
        count_over_threshold=int((diff_px > threshold).sum()),
        psnr=psnr,
        cts_failed_a=int(unmatched_a.sum()),
        cts_failed_b=int(unmatched_b.sum()),
        cts_failed_pixels=failed,
        passed=failed == 0,
    )


def _heat_lut() -> np.ndarray:
    # An inferno-like ramp (dark purple -> red -> orange -> pale yellow), brightness rising
    # throughout. Difference d maps to t = 0.2 + 0.8 log(d) / log(255): logarithmic, so a
    # difference of 1 (rounding) is a visible purple and 2, 4, 8 ... are distinct steps.
    stops_t = np.array([0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])
    stops_rgb = np.array(
        [[66, 10, 104], [106, 23, 110], [147, 38, 103], [188, 55, 84], [221, 81, 58],
         [243, 120, 25], [252, 165, 10], [252, 215, 70], [252, 255, 164]], dtype=np.float64
    )  # fmt: skip
    d = np.arange(1, 256, dtype=np.float64)
    t = 0.2 + 0.8 * np.log(d) / np.log(255.0)
    lut = np.zeros((256, 3), dtype=np.uint8)  # d = 0 stays black
    for c in range(3):
        lut[1:, c] = np.rint(np.interp(t, stops_t, stops_rgb[:, c]))
    return lut


_HEAT_LUT = _heat_lut()  # a constant table, computed once at import


def diff_heatmap(a, b) -> np.ndarray:
    """A picture of where and how much two images differ, to save as PNG.

    Each pixel shows the largest absolute channel difference ``d``: black when ``d = 0``,
    otherwise a colour on a logarithmic dark-purple -> red -> yellow -> pale-yellow ramp
    (``d = 1`` purple, about 16 orange-red, 255 pale yellow), so a difference of 1 is visible.

    Parameters
    ----------
    a, b : (H, W, 3) uint8 (or shapes :func:`as_rgb8` accepts), the same size

    Returns
    -------
    (H, W, 3) uint8 ndarray
        Row 0 at the top, like the inputs.
    """
    return _HEAT_LUT[max_channel_diff(a, b)]
