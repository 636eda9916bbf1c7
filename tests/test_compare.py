"""softraster.compare and `softraster compare`: exact oracles on tiny hand-built images."""

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_array_equal
from PIL import Image

from softraster.cli import main
from softraster.compare import (
    as_rgb8,
    compare_images,
    diff_heatmap,
    load_image,
    max_channel_diff,
    position_deviation_compare,
)


def flat(h=4, w=5, value=100):
    return np.full((h, w, 3), value, dtype=np.uint8)


def edge(h=3, w=8, x0=4):
    """Black left of column x0, white from x0 on: a vertical edge."""
    img = np.zeros((h, w, 3), dtype=np.uint8)
    img[:, x0:] = 255
    return img


# ---- statistics -------------------------------------------------------------------------


def test_identical_images():
    a = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    r = compare_images(a, a.copy())
    assert (r.width, r.height, r.pixels) == (5, 4, 20)
    assert r.pixels_equal == 20
    assert r.max_diff == (0, 0, 0)
    assert r.histogram == [20] + [0] * 255
    assert r.count_over_threshold == 0
    assert r.psnr == math.inf
    assert (r.cts_failed_a, r.cts_failed_b, r.cts_failed_pixels) == (0, 0, 0)
    assert r.passed and r.ok


def test_single_pixel_difference():
    a = flat()
    b = a.copy()
    b[2, 3] = (97, 107, 100)  # diffs 3, 7, 0: both signs, one channel equal
    r = compare_images(a, b)
    assert r.pixels_equal == 19
    assert r.max_diff == (3, 7, 0)
    assert r.histogram[0] == 19 and r.histogram[7] == 1 and sum(r.histogram) == 20
    assert r.count_over_threshold == 1
    assert (r.cts_failed_a, r.cts_failed_b, r.cts_failed_pixels) == (1, 1, 1)
    assert not r.passed and not r.ok
    mse = (3**2 + 7**2) / (4 * 5 * 3)
    # the implementation may order the float operations differently: allow last-bit rounding
    assert r.psnr == pytest.approx(10 * math.log10(255**2 / mse), rel=1e-12)
    assert_array_equal(max_channel_diff(a, b), np.where(np.arange(20).reshape(4, 5) == 13, 7, 0))


def test_threshold_boundary_every_channel():
    a = flat()
    b = a.copy()
    b[1, 1, 2] = 105  # blue off by 5
    at = compare_images(a, b, threshold=5)
    assert at.passed and at.count_over_threshold == 0  # diff == threshold passes
    below = compare_images(a, b, threshold=4)
    assert not below.passed and below.count_over_threshold == 1 and below.cts_failed_pixels == 1
    # one channel over is enough to fail, even if the others are equal or close
    b[1, 1] = (104, 100, 106)
    assert not compare_images(a, b, threshold=5).passed


def test_bad_threshold_and_deviation():
    a = flat()
    with pytest.raises(ValueError, match="threshold must be >= 0"):
        compare_images(a, a, threshold=-1)
    with pytest.raises(ValueError, match="deviation must be an integer"):
        compare_images(a, a, deviation=0.5)


# ---- position deviation (dEQP intThresholdPositionDeviationCompare) -----------------------


def test_shifted_edge_needs_deviation_one():
    a, b = edge(x0=4), edge(x0=5)  # B's edge one pixel to the right
    r0 = compare_images(a, b, deviation=0)
    assert not r0.passed and r0.cts_failed_pixels == 3  # column 4, all 3 rows
    r1 = compare_images(a, b, deviation=1)
    assert r1.passed and r1.cts_failed_pixels == 0
    assert r1.count_over_threshold == 3  # the per-position count does not move


def test_two_pixel_shift_needs_deviation_two():
    a, b = edge(x0=3), edge(x0=5)
    r1 = compare_images(a, b, deviation=1)
    # A's white column 3 sees only black in B's columns 2-4; B's black column 4 sees only
    # white in A's columns 3-5. Different columns, so 2 x 3 failing positions.
    assert (r1.cts_failed_a, r1.cts_failed_b, r1.cts_failed_pixels) == (3, 3, 6)
    assert compare_images(a, b, deviation=2).passed


def test_missing_thin_line_caught_from_one_side_only():
    # B has a 1-pixel line that A lacks. Every pixel of A (all black) finds a black pixel
    # of B beside it, so A against B passes; only B against A sees the line.
    a = np.zeros((6, 6, 3), dtype=np.uint8)
    b = a.copy()
    b[1:5, 2] = 255
    unmatched_a, unmatched_b = position_deviation_compare(a, b, deviation=1)
    assert not unmatched_a.any()
    expected = np.zeros((6, 6), dtype=bool)
    expected[1:5, 2] = True
    assert_array_equal(unmatched_b, expected)
    r = compare_images(a, b, deviation=1)
    assert (r.cts_failed_a, r.cts_failed_b, r.cts_failed_pixels, r.passed) == (0, 4, 4, False)
    swapped = compare_images(b, a, deviation=1)
    assert (swapped.cts_failed_a, swapped.cts_failed_b, swapped.passed) == (4, 0, False)


def test_window_is_clipped_at_border_not_wrapped():
    # A white pixel at the left border; B has it at the right border. Wrapping would match.
    a = np.zeros((1, 5, 3), dtype=np.uint8)
    b = a.copy()
    a[0, 0] = 255
    b[0, 4] = 255
    r = compare_images(a, b, deviation=1)
    assert (r.cts_failed_a, r.cts_failed_b) == (1, 1)
    assert compare_images(a, b, deviation=100).passed  # a radius past the image is fine


def test_threshold_and_deviation_together():
    a = edge(x0=4)
    b = edge(x0=5)
    b[b == 255] = 250  # shifted and 5 darker
    assert not compare_images(a, b, threshold=4, deviation=1).passed
    assert compare_images(a, b, threshold=5, deviation=1).passed


# ---- input shapes --------------------------------------------------------------------------


def test_alpha_dropped_and_gray_broadcast():
    rgba = np.zeros((2, 3, 4), dtype=np.uint8)
    other = rgba.copy()
    other[..., 3] = 255
    assert compare_images(rgba, other).pixels_equal == 6
    gray = np.array([[0, 10, 20], [30, 40, 50]], dtype=np.uint8)
    assert_array_equal(as_rgb8(gray), np.repeat(gray[:, :, None], 3, axis=2))
    assert compare_images(gray, np.repeat(gray[:, :, None], 3, axis=2)).passed


def test_size_mismatch_names_both_sizes():
    with pytest.raises(ValueError, match=r"A is 5x4, B is 4x5"):
        compare_images(flat(4, 5), flat(5, 4))


@pytest.mark.parametrize(
    "img, words",
    [
        (np.zeros((2, 2, 3), np.float32), "dtype float32"),
        (np.zeros((2, 2, 2), np.uint8), "(2, 2, 2)"),
        (np.zeros((0, 2, 3), np.uint8), "empty"),
    ],
)
def test_bad_arrays(img, words):
    with pytest.raises(ValueError) as info:
        compare_images(img, img)
    assert words in str(info.value)


# ---- heat-map -------------------------------------------------------------------------------


def test_heatmap_black_where_equal_visible_at_one_and_brighter_with_size():
    a = np.zeros((1, 256, 3), dtype=np.uint8)
    b = a.copy()
    b[0, :, 1] = np.arange(256)  # pixel x differs by x
    heat = diff_heatmap(a, b)
    assert heat.shape == (1, 256, 3) and heat.dtype == np.uint8
    assert_array_equal(heat[0, 0], (0, 0, 0))
    assert heat[0, 1].max() >= 64  # a difference of 1 must not look black
    brightness = heat[0].astype(float) @ [0.2126, 0.7152, 0.0722]  # Rec. 709 luma
    assert (np.diff(brightness) >= 0).all()
    assert brightness[255] > brightness[16] > brightness[2] > brightness[1]
    assert_array_equal(diff_heatmap(a, a), np.zeros((1, 256, 3), np.uint8))


# ---- loading files --------------------------------------------------------------------------


def test_load_png_modes_and_npy(tmp_path):
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3) * 10
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    assert_array_equal(load_image(tmp_path / "rgb.png"), rgb)
    rgba = np.concatenate([rgb, np.full((2, 3, 1), 7, np.uint8)], axis=2)
    Image.fromarray(rgba).save(tmp_path / "rgba.png")
    assert_array_equal(load_image(tmp_path / "rgba.png"), rgb)  # alpha dropped, not composited
    gray = rgb[:, :, 0]
    Image.fromarray(gray).save(tmp_path / "gray.png")
    assert_array_equal(load_image(tmp_path / "gray.png"), np.repeat(gray[:, :, None], 3, axis=2))
    np.save(tmp_path / "frame.npy", rgb)
    loaded = load_image(tmp_path / "frame.npy")
    assert loaded.dtype == np.uint8 and loaded.shape == (2, 3, 3)
    assert_array_equal(loaded, rgb)


def test_load_errors_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothere.png"):
        load_image(tmp_path / "nothere.png")
    np.save(tmp_path / "linear.npy", np.zeros((2, 3, 3), np.float32))
    with pytest.raises(ValueError, match=r"linear\.npy.*float32.*\(2, 3, 3\)"):
        load_image(tmp_path / "linear.npy")
    (tmp_path / "junk.png").write_bytes(b"not a png at all")
    with pytest.raises(ValueError, match="junk.png"):
        load_image(tmp_path / "junk.png")
    (tmp_path / "junk.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(ValueError, match="junk.npy"):
        load_image(tmp_path / "junk.npy")
    Image.fromarray(np.zeros((2, 2), np.uint16)).save(tmp_path / "deep.png")  # 16-bit gray
    with pytest.raises(ValueError, match=r"deep\.png.*not 8 bits"):
        load_image(tmp_path / "deep.png")


# ---- the command line -----------------------------------------------------------------------


@pytest.fixture
def images(tmp_path, monkeypatch):
    """Write a few images; run in tmp_path, so relative outputs land there."""
    monkeypatch.chdir(tmp_path)
    Image.fromarray(edge(x0=4)).save(tmp_path / "ref.png")
    np.save(tmp_path / "same.npy", edge(x0=4))
    np.save(tmp_path / "shifted.npy", edge(x0=5))
    np.save(tmp_path / "small.npy", edge(h=2, x0=4))
    np.save(tmp_path / "float.npy", edge(x0=4).astype(np.float64) / 255)
    return tmp_path


INPUTS = {"ref.png", "same.npy", "shifted.npy", "small.npy", "float.npy"}


def outputs(folder):
    """Every file in ``folder`` that is not one of the fixture's inputs (temporary files too)."""
    return sorted(p.name for p in folder.iterdir() if p.name not in INPUTS)


def test_cli_identical_exit_0_writes_nothing_unless_named(images, capsys):
    for _ in range(2):  # and again, in the same folder: nothing is in the way
        assert main(["compare", "ref.png", "same.npy"]) == 0
        out = capsys.readouterr().out
        assert "pixels equal:       24 (100.000 %)" in out and "PSNR:               inf" in out and "PASS" in out
        assert "wrote" not in out
        assert outputs(images) == []
    assert main(["compare", "ref.png", "same.npy", "--json", "d.json", "--heatmap", "d.png"]) == 0
    assert outputs(images) == ["d.json", "d.png"]
    report = json.loads((images / "d.json").read_text())
    assert report["psnr_db"] is None and report["passed"] is True and report["histogram"] == {"0": 24}
    assert report["a"] == "ref.png" and report["b"] == "same.npy"
    assert_array_equal(load_image(images / "d.png"), np.zeros((3, 8, 3), np.uint8))


def test_cli_difference_exit_1_then_0_with_deviation(images, capsys):
    assert main(["compare", "ref.png", "shifted.npy", "--json", "r.json", "--heatmap", "h.png"]) == 1
    assert "FAIL, failing pixels 3" in capsys.readouterr().out
    report = json.loads((images / "r.json").read_text())
    assert report["count_over_threshold"] == 3 and report["histogram"] == {"0": 21, "255": 3}
    assert report["max_diff"] == {"R": 255, "G": 255, "B": 255} and report["cts_failed_pixels"] == 3
    mse = 3 * 3 * 255**2 / 72
    assert report["psnr_db"] == pytest.approx(10 * math.log10(255**2 / mse), rel=1e-12)  # JSON float round trip
    assert main(["compare", "ref.png", "shifted.npy", "--deviation", "1"]) == 0


@pytest.mark.parametrize(
    "b, message",
    [("small.npy", "A is 8x3, B is 8x2"), ("missing.png", "missing.png"), ("float.npy", "float64")],
)
def test_cli_bad_input_exit_2_and_no_output(images, capsys, b, message):
    assert main(["compare", "ref.png", b, "--heatmap", "h.png", "--json", "r.json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("softraster compare: error:") and message in err and "Traceback" not in err
    assert outputs(images) == []  # nothing written, not even a temporary file


@pytest.mark.parametrize("threshold", ["256", "300", "-1"])
def test_cli_threshold_outside_0_255_is_refused(images, capsys, threshold):
    with pytest.raises(SystemExit) as info:
        main(["compare", "ref.png", "same.npy", "-t", threshold])
    assert info.value.code == 2 and "0..255" in capsys.readouterr().err


def test_cli_no_output_when_a_folder_is_missing_or_writing_fails(images, capsys, monkeypatch):
    assert main(["compare", "ref.png", "shifted.npy", "--heatmap", "h.png", "--json", "nodir/r.json"]) == 2
    assert "nodir" in capsys.readouterr().err
    assert outputs(images) == []  # the heat-map was not written either

    def broken(a, b):
        raise OSError("disk full")

    monkeypatch.setattr("softraster.cli.compare.diff_heatmap", broken)
    assert main(["compare", "ref.png", "shifted.npy", "--heatmap", "h.png"]) == 2
    assert "disk full" in capsys.readouterr().err
    assert outputs(images) == []  # the temporary file was removed


def test_cli_refuses_to_overwrite_a_named_file_without_force_exit_3(images, capsys):
    (images / "d.json").write_text("keep me")
    assert main(["compare", "ref.png", "same.npy", "--heatmap", "d.png", "--json", "d.json"]) == 3
    err = capsys.readouterr().err
    assert err == "softraster compare: not written: d.json exists; pass --force to replace it (nothing was written)\n"
    assert (images / "d.json").read_text() == "keep me"
    assert not (images / "d.png").exists()  # refused before writing either
    assert main(["compare", "ref.png", "same.npy", "--heatmap", "d.png", "--json", "d.json", "--force"]) == 0
    assert json.loads((images / "d.json").read_text())["passed"] is True
    assert main(["compare", "ref.png", "same.npy", "--heatmap", "d.png", "--json", "d.json", "-f"]) == 0


def test_cli_the_same_file_twice_is_bad_input(images, capsys):
    assert main(["compare", "ref.png", "same.npy", "--heatmap", "d.out", "--json", "./d.out"]) == 2
    assert "would be the same file" in capsys.readouterr().err and outputs(images) == []


def test_cli_help_explains_exit_codes(capsys):
    with pytest.raises(SystemExit) as info:
        main(["compare", "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    assert "exit status" in text and "deviation" in text and "--force" in text
    for status in ("0", "1", "2", "3", "130", "141"):
        assert f"\n  {status} " in text


def test_cli_json_dash_prints_the_report_instead_of_the_summary(images, capsys):
    assert main(["compare", "ref.png", "shifted.npy", "--json", "-"]) == 1
    out = capsys.readouterr().out
    report = json.loads(out)
    assert report["count_over_threshold"] == 3 and report["a"] == "ref.png" and report["b"] == "shifted.npy"
    assert outputs(images) == []  # no file named '-'


# ---- the deviation search against the definition -----------------------------------------


def _unmatched_by_definition(a, b, threshold, deviation):
    """dEQP's loop, pixel by pixel over the clipped window: the oracle for the fast search."""
    h, w = a.shape[:2]
    out = np.ones((h, w), bool)
    for y in range(h):
        for x in range(w):
            win = b[max(0, y - deviation) : y + deviation + 1, max(0, x - deviation) : x + deviation + 1].astype(int)
            out[y, x] = not (np.abs(win - a[y, x].astype(int)) <= threshold).all(axis=2).any()
    return out


@pytest.mark.parametrize("seed", range(12))
def test_deviation_search_equals_the_definition(seed):
    rng = np.random.default_rng(seed)
    h, w = rng.integers(1, 12, size=2)
    # few levels, so that matches within the threshold and window are neither rare nor certain
    levels = rng.integers(2, 7)
    a = (rng.integers(0, levels, size=(h, w, 3)) * (255 // (levels - 1))).astype(np.uint8)
    b = a.copy()
    flip = rng.random((h, w)) < 0.4
    b[flip] = rng.integers(0, 256, size=(int(flip.sum()), 3))
    for threshold in (0, 3, 60):
        for deviation in (0, 1, 2, 5, max(h, w), 40):  # at and far beyond the image's sides
            ua, ub = position_deviation_compare(a, b, threshold, deviation)
            assert_array_equal(ua, _unmatched_by_definition(a, b, threshold, deviation))
            assert_array_equal(ub, _unmatched_by_definition(b, a, threshold, deviation))


def test_deviation_at_or_beyond_the_shorter_side():
    a = np.zeros((3, 40, 3), np.uint8)
    b = a.copy()
    b[0, 0] = 200  # b's one bright pixel has no match in a; every pixel of a has black ones near
    for deviation in (3, 39, 40, 1000):
        ua, ub = position_deviation_compare(a, b, 0, deviation)
        assert not ua.any() and np.flatnonzero(ub).tolist() == [0]
