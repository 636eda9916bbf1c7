"""Stage 5: the depth test, ``GL_LESS`` against a 24-bit buffer cleared to 1.0.

GL tests fragments one after another; the survivor of a pixel is the first fragment, in
submission order, with the smallest quantised depth. That is the lexicographic minimum of
``(depth24, seq)`` over the pixel's fragments, with the cleared buffer counting as the
earliest entry. The buffer therefore holds one ``uint64`` key per pixel,
``depth24 << 40 | seq``, and the order in which chunks of fragments arrive does not matter.
With the depth test off, the last fragment wins and the depth buffer is left alone.
"""

from __future__ import annotations

import numpy as np

from .raster import DEPTH_BITS, DEPTH_MAX

SEQ_BITS = 64 - DEPTH_BITS  # the key packs depth and submission index into one uint64
SEQ_LIMIT = 1 << SEQ_BITS  # submission indices must stay below this
CLEAR_KEY = np.uint64(DEPTH_MAX << SEQ_BITS)


#: the float32 depth format's keys: the bits of a depth in [0, 1] (below 2**30), then seq
FLOAT_SEQ_BITS = 34
_ONE_F32_BITS = int(np.float32(1.0).view(np.int32))
#: a key that never passes the test (fragments a homogeneous rasterizer clips by depth)
NEVER = np.uint64(np.iinfo(np.uint64).max)


def _seq_bits(depth_format: str) -> int:
    return SEQ_BITS if depth_format == "unorm24" else FLOAT_SEQ_BITS


def fragment_keys(d24: np.ndarray, seq: np.ndarray, depth_test: bool, depth_format: str = "unorm24",
                  may_be_negative: bool = True) -> np.ndarray:
    """``(F,) uint64`` keys; smaller wins. Depth off: the latest ``seq`` wins.

    ``d24`` is :func:`~softraster.pipeline.raster.depth24`'s (24-bit value or, for
    ``depth_format="float32"``, float bits); a negative one (clipped by depth, or a NaN depth)
    never wins. ``may_be_negative=False``: the caller knows that none is negative (depths that
    are finite and clamped to [0, 1], as the reference's always are), which spares a scan of
    ``d24``.
    """
    if depth_test:
        key = (d24.astype(np.uint64) << np.uint64(_seq_bits(depth_format))) | seq.astype(np.uint64)
    else:
        key = (np.uint64(SEQ_LIMIT - 1) - seq.astype(np.uint64))
    if depth_test and depth_format != "unorm24" and np.any(seq >= (1 << FLOAT_SEQ_BITS)):
        raise ValueError(f"the float32 depth format supports fewer than 2**{FLOAT_SEQ_BITS} triangles")
    if may_be_negative:
        negative = d24 < 0
        if negative.any():
            key[negative] = NEVER if depth_test else np.uint64(SEQ_LIMIT)
    return key


def clear_keys(n_pixels: int, depth_test: bool, depth_format: str = "unorm24") -> np.ndarray:
    """The key buffer of a cleared framebuffer, ``(H*W,) uint64``."""
    if not depth_test:
        return np.full(n_pixels, np.uint64(SEQ_LIMIT), dtype=np.uint64)
    if depth_format == "unorm24":
        return np.full(n_pixels, CLEAR_KEY, dtype=np.uint64)
    return np.full(n_pixels, np.uint64(_ONE_F32_BITS << FLOAT_SEQ_BITS), dtype=np.uint64)


def depth_test(key_buffer: np.ndarray, pix: np.ndarray, key: np.ndarray) -> np.ndarray:
    """Merge fragments into ``key_buffer`` (in place); return the ``(F,) bool`` new winners.

    A fragment wins if its key beats what the pixel held and every other fragment of the
    pixel in this batch. Winners of a later batch may overwrite those of an earlier one.
    """
    before = key_buffer[pix]
    np.minimum.at(key_buffer, pix, key)
    return (key < before) & (key == key_buffer[pix])


def depth_from_keys(key_buffer: np.ndarray, depth_format: str = "unorm24") -> np.ndarray:
    """``(N,) float32`` window depth the 24-bit (or float32) buffer holds (depth-test keys)."""
    d = key_buffer >> np.uint64(_seq_bits(depth_format))
    if depth_format != "unorm24":
        return d.astype(np.int32).view(np.float32)
    return (d.astype(np.float64) / DEPTH_MAX).astype(np.float32)


def seq_from_keys(key: np.ndarray, depth_test: bool) -> np.ndarray:
    """``(N,) int64`` the submission index ``seq`` of :func:`fragment_keys`' keys of fragments
    that won (unorm24): the low ``SEQ_BITS``, or ``SEQ_LIMIT - 1 - key`` with the depth test off."""
    top = np.uint64(SEQ_LIMIT - 1)
    return ((key & top) if depth_test else (top - key)).astype(np.int64)


def first_of_equals(pix: np.ndarray, won: np.ndarray) -> np.ndarray:
    """Keep only the first of several winners of one pixel (``(F,) bool`` in and out).

    Keys are unique per triangle, but the pieces of one clipped triangle share theirs; if
    snapping makes two pieces meet at a centre, the first piece stays, as ``GL_LESS`` keeps
    the earlier of two equal fragments, whichever chunks they arrive in.
    """
    idx = np.flatnonzero(won)
    _, first = np.unique(pix[idx], return_index=True)
    if first.size == idx.size:
        return won
    out = np.zeros_like(won)
    out[idx[first]] = True
    return out
