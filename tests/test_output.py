"""The output stage (``docs/PIPELINE.md`` step 11): clamp, exact sRGB (or linear) to 8 bits, the clear colour."""

from __future__ import annotations

import numpy as np
import pytest

import softraster as sr
from softraster.pipeline import output
from softraster.testing import flat_scene, pixels_to_ndc, triangle_soup

F32 = np.float32


def srgb_formula(c: np.ndarray) -> np.ndarray:
    """The sRGB encoding formula, written out again here in float64 (unrounded, in [0, 1])."""
    c = np.asarray(c, np.float64)
    hi = 1.055 * np.power(np.maximum(c, 0.0031308), 1.0 / 2.4) - 0.055
    return np.where(c < 0.0031308, 12.92 * c, hi)


def srgb_decode(k: np.ndarray) -> np.ndarray:
    """The exact inverse of the formula, float64: code ``k`` (0..255) -> linear."""
    s = np.asarray(k, np.float64) / 255.0
    return np.where(s <= 0.04045, s / 12.92, ((s + 0.055) / 1.055) ** 2.4)


def test_clear_colour_02_encodes_to_124():
    frame = sr.render(flat_scene([], 5, 3), "numpy")
    np.testing.assert_array_equal(frame.color, np.full((3, 5, 3), 124, np.uint8))
    np.testing.assert_array_equal(frame.linear, np.full((3, 5, 3), F32(0.2)))
    np.testing.assert_array_equal(frame.depth, np.ones((3, 5), F32))
    np.testing.assert_array_equal(frame.primitive, np.full((3, 5), -1))


def test_clear_colour_with_srgb_off_rounds_linear():
    frame = sr.render(flat_scene([], 5, 3, srgb=False), "numpy")
    np.testing.assert_array_equal(frame.color, np.full((3, 5, 3), 51, np.uint8))  # 0.2 * 255 = 51


def test_every_code_round_trips():
    k = np.arange(256)
    linear = srgb_decode(k).astype(F32)
    np.testing.assert_array_equal(output.encode(linear, True), k.astype(np.uint8))


def test_encoder_matches_the_formula_on_random_float32_values():
    rng = np.random.default_rng(20240611)
    c = np.concatenate([
        rng.random(200_000, dtype=np.float32),
        (rng.random(50_000) * 0.01).astype(F32),  # the linear segment and its joint
        np.array([0.0, 1.0, 0.0031308, np.nextafter(F32(0.0031308), F32(0)), np.finfo(F32).tiny, 1e-30], F32),
    ])
    # every float32 near each code boundary: 8 neighbours on each side of where k + 1/2 lies
    bounds = srgb_decode(np.arange(255) + 0.5).astype(F32)
    near = bounds[:, None]
    steps = [near]
    up, down = near, near
    for _ in range(8):
        up, down = np.nextafter(up, F32(2)), np.nextafter(down, F32(-1))
        steps += [up, down]
    c = np.concatenate([c, np.clip(np.concatenate(steps, axis=1).ravel(), 0, 1).astype(F32)])
    scaled = 255.0 * srgb_formula(c.astype(np.float64))
    # A float64 evaluation of pow is within a few ulp (1e-13 of a code) of the exact value;
    # where the exact value lies that close to k + 1/2 the two may round differently. No
    # float32 input falls there (the nearest come within ~1e-5 of a code), but say so.
    tie = np.abs(scaled - np.floor(scaled) - 0.5) < 1e-9
    assert tie.sum() == 0
    want = np.floor(scaled + 0.5).astype(np.uint8)
    got = output.encode(c, True)
    bad = np.flatnonzero(got != want)
    assert bad.size == 0, f"{bad.size} values differ, e.g. c={c[bad[:5]]!r}: got {got[bad[:5]]}, want {want[bad[:5]]}"


def test_srgb_off_rounds_the_linear_value():
    rng = np.random.default_rng(7)
    c = np.concatenate([rng.random(100_000, dtype=np.float32), (np.arange(256) / 255.0).astype(F32),
                        ((np.arange(255) + 0.5) / 255.0).astype(F32)])
    want = np.floor(c.astype(np.float64) * 255.0 + 0.5).astype(np.uint8)
    np.testing.assert_array_equal(output.encode(c, False), want)


def test_clamp_to_unit_range_and_nan_to_zero():
    got = output.clamp01(np.array([-1.0, -0.0, 0.5, 1.0, 1.5, np.inf, -np.inf, np.nan], F32))
    np.testing.assert_array_equal(got, np.array([0.0, 0.0, 0.5, 1.0, 1.0, 1.0, 0.0, 0.0], F32))
    assert got.dtype == np.float32


@pytest.mark.parametrize("srgb", [True, False])
def test_rendered_colours_are_clamped_then_encoded(srgb):
    """Vertex colours pass through the flat scene's shader; above 1 clamps to 255, below 0 to 0."""
    colours = [(1.75, -0.5, 0.5)]
    pos = pixels_to_ndc([0, 0, 4], [0, 4, 0], 4, 4)
    frame = sr.render(flat_scene(triangle_soup(pos, colours), 4, 4, srgb=srgb), "numpy")
    inside = frame.covered
    assert inside.sum() == 6
    half = 188 if srgb else 128  # 255 * srgb(0.5) = 187.516; 255 * 0.5 = 127.5 -> 128
    np.testing.assert_array_equal(frame.color[inside], np.tile([255, 0, half], (6, 1)))
    np.testing.assert_array_equal(frame.linear[inside], np.tile(np.array([1.0, 0.0, 0.5], F32), (6, 1)))


def test_srgb_buckets_give_the_search_answer_at_every_bucket_edge_and_threshold():
    """The sRGB encoder's bucket lookup (``output.srgb_buckets``) against the plain search
    among the thresholds: both ends of every bucket of float32 values in [0, 1], the float32
    values next to every threshold, and -0.0."""
    one = int(F32(1.0).view(np.uint32))
    starts = np.arange(0, one + 1, 1 << output.BUCKET_SHIFT, dtype=np.uint32)
    ends = np.minimum(starts + np.uint32((1 << output.BUCKET_SHIFT) - 1), np.uint32(one))
    near = output.SRGB_THRESHOLDS.astype(F32)[:, None]
    steps = [near]
    up, down = near, near
    for _ in range(4):
        up, down = np.nextafter(up, F32(2)), np.nextafter(down, F32(-1))
        steps += [up, down]
    c = np.concatenate([starts.view(F32), ends.view(F32), np.concatenate(steps, axis=1).ravel(), [F32(-0.0)]])
    want = np.searchsorted(output.SRGB_THRESHOLDS, c.astype(np.float64), side="right").astype(np.uint8)
    np.testing.assert_array_equal(output.encode(c, True), want)
    assert np.unique(want).size == 256  # every code is reached
