"""Stage 7: the colour buffer's conversion: clamp to [0, 1], then sRGB (or linear) to 8 bits.

The sRGB encoder is the exact formula (``12.92 c`` below 0.0031308, else
``1.055 c^(1/2.4) - 0.055``), **exactly rounded**: rather than evaluating ``pow`` (whose
last bit differs between libms), a float32 value is placed among the 255 linear values at
which the exactly computed code crosses ``k + 1/2``. The thresholds are computed once in
float64 from the inverse formula; the result is the same on every machine and backend.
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
    if srgb:
        return np.searchsorted(SRGB_THRESHOLDS, linear, side="right").astype(np.uint8)
    return np.floor(linear.astype(np.float64) * 255.0 + 0.5).astype(np.uint8)
