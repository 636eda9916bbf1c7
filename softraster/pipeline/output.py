"""Stage 7: the colour buffer's conversion: clamp to [0, 1], then sRGB (or linear) to 8 bits.

The sRGB encoder is the exact formula (``12.92 c`` below 0.0031308, else
``1.055 c^(1/2.4) - 0.055``), **exactly rounded**: rather than evaluating ``pow`` (whose
last bit differs between libms), a float32 value is placed among the 255 linear values at
which the exactly computed code crosses ``k + 1/2`` (:func:`srgb_buckets` narrows it to two
codes by its leading bits, one comparison picks between them). The thresholds are computed
once in float64 from the inverse formula; the result is the same on every machine and backend.
"""

from __future__ import annotations

import numpy as np

F32 = np.float32


def srgb_to_linear(s: np.ndarray) -> np.ndarray:
    """The inverse sRGB transfer function, float64 in, float64 out."""
    s = np.asarray(s, dtype=np.float64)
    return np.where(s <= 12.92 * 0.0031308, s / 12.92, ((s + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """The sRGB transfer function (the formula, unrounded), float64."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c < 0.0031308, 12.92 * c, 1.055 * np.power(np.maximum(c, 0.0031308), 1 / 2.4) - 0.055)


#: ``(255,) float64``: code k+1 starts at linear value SRGB_THRESHOLDS[k].
SRGB_THRESHOLDS = srgb_to_linear((np.arange(255) + 0.5) / 255.0)

#: float32 values share a bucket of :func:`srgb_buckets` when their bit patterns do but for
#: the last 16 bits (the sign, the exponent and 7 bits of the mantissa pick the bucket).
BUCKET_SHIFT = 16


def srgb_buckets(thresholds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A lookup with the answers of ``np.searchsorted(thresholds, c, side="right")`` for every
    float32 ``c`` in [0, 1]: ``(first, bounds)``.

    ``first`` ``(B,) uint8``: the answer for the smallest float32 of each bucket of
    ``2**16`` consecutive bit patterns; ``bounds`` ``(T + 1,) float64``: the thresholds, then
    +inf. No bucket holds more than one threshold (checked here), so the answer for ``c`` in
    bucket ``b`` is ``first[b] + (bounds[first[b]] <= c)``: the same comparison.
    """
    bits = np.arange((int(np.float32(1.0).view(np.uint32)) >> BUCKET_SHIFT) + 1, dtype=np.uint32) << BUCKET_SHIFT
    first = np.searchsorted(thresholds, bits.view(np.float32).astype(np.float64), side="right")
    last_bits = bits | np.uint32((1 << BUCKET_SHIFT) - 1)
    last = np.searchsorted(thresholds, last_bits.view(np.float32).astype(np.float64), side="right")
    if (last - first).max() > 1 or thresholds.shape[0] > 255:
        raise ValueError("srgb_buckets: a bucket of float32 values holds two thresholds")
    return first.astype(np.uint8), np.append(thresholds.astype(np.float64), np.inf)


#: :func:`srgb_buckets` of :data:`SRGB_THRESHOLDS` ``(first, bounds)``: the encoder's lookup
SRGB_BUCKETS = srgb_buckets(SRGB_THRESHOLDS)


def clamp01(linear: np.ndarray) -> np.ndarray:
    """Clamp colour to [0, 1] as a fixed-point colour buffer does; NaN becomes 0."""
    return np.clip(np.where(np.isnan(linear), F32(0.0), linear), 0.0, 1.0).astype(F32)


#: how an encoder may round (GL: "one of the two closest integers, rounding to nearest
#: preferred"): ``"nearest"`` (the reference), ``"down"``, ``"up"``, or ``"far"`` (always the
#: other of the two: the worst a legal encoder may do)
ENCODER_ROUNDINGS = ("nearest", "down", "up", "far")


def exact_codes(linear: np.ndarray, srgb: bool) -> np.ndarray:
    """Clamped linear colour -> the exact, unrounded 8-bit code ``255 * encode(c)``, float64."""
    return 255.0 * (linear_to_srgb(linear) if srgb else linear.astype(np.float64))


def encode(linear: np.ndarray, srgb: bool, rounding: str = "nearest") -> np.ndarray:
    """Clamped linear colour (any shape, float32) -> uint8 codes, sRGB or linear.

    ``rounding`` other than ``"nearest"`` is another legal encoder (:data:`ENCODER_ROUNDINGS`),
    from the exact, unrounded code.
    """
    if rounding != "nearest":
        if rounding not in ENCODER_ROUNDINGS:
            raise ValueError(f"encoder rounding must be one of {ENCODER_ROUNDINGS}, got {rounding!r}")
        exact = exact_codes(linear, srgb)
        down, up = np.floor(exact), np.ceil(exact)
        if rounding == "far":
            near = encode(linear, srgb).astype(np.float64)
            code = np.where(near == down, up, down)
        else:
            code = down if rounding == "down" else up
        return np.clip(code, 0, 255).astype(np.uint8)
    if srgb and linear.dtype == F32:
        # the code is the number of thresholds at or below the value: found by its bucket
        # (srgb_buckets), then one comparison (as fast as a table, and as exact as the search)
        bucket = (linear.view(np.uint32) & np.uint32(0x7FFFFFFF)) >> np.uint32(BUCKET_SHIFT)  # (-0.0: bucket 0)
        first = np.take(SRGB_BUCKETS[0], bucket)
        return first + (np.take(SRGB_BUCKETS[1], first) <= linear)
    if srgb:
        return np.searchsorted(SRGB_THRESHOLDS, linear, side="right").astype(np.uint8)
    return np.floor(linear.astype(np.float64) * 255.0 + 0.5).astype(np.uint8)
