"""The pytest plugin, run by pytest's own ``pytester``: options, stored references, results, summary.

Every inner suite checks small renders (figure 2 at 160 x 90) that this module makes once
and saves where the inner tests read them, so the inner tests render nothing themselves: the
reference renders they cause are counted through ``softraster.render.render``.
"""

import json
import subprocess
import sys
import tempfile

import numpy as np
import pytest

import softraster
from softraster.figures import figure_scene
from softraster.images import save_png
from softraster.testing.reference import image_under_test

pytest_plugins = ["pytester"]

SIZE = dict(width=160, height=90)
VIEW = "fig2-top"


@pytest.fixture(autouse=True)
def _numba_stays_imported(monkeypatch):
    """Pytester takes out of ``sys.modules`` what an inline run imported; Numba imports some of
    its modules when it first compiles something, and imported a second time they register
    their typing templates again, so that every later compile in this process failed ("cannot
    augment Function(<built-in function eq>)": the next test module's crosscheck exited 2).
    Numba's and llvmlite's modules stay."""
    import _pytest.pytester

    snapshot = _pytest.pytester.SysModulesSnapshot

    def keeping_numba(preserve=None):
        return snapshot(lambda name: name.startswith(("numba", "llvmlite")) or bool(preserve and preserve(name)))

    monkeypatch.setattr(_pytest.pytester, "SysModulesSnapshot", keeping_numba)


@pytest.fixture(scope="module")
def images():
    """The reference's picture of VIEW at 160 x 90, and a wrong one (sRGB encode missing)."""
    scene = figure_scene(VIEW, **SIZE)
    return softraster.render(scene).color, softraster.render(scene.replace(srgb=False)).color


@pytest.fixture
def suite(pytester, images, monkeypatch):
    """A pytester folder holding good.png / bad.png (and .npy twins); ``suite.renders`` counts reference renders."""
    good, bad = images
    for name, img in (("good", good), ("bad", bad)):
        save_png(pytester.path / f"{name}.png", img)
        np.save(pytester.path / f"{name}.npy", img)
    calls = []
    module = sys.modules["softraster.render"]  # (softraster.render is the function)
    real = module.render

    def counting(scene, *args, **kwargs):
        if "tolerance" in kwargs:  # a reference with its bounds (the diagnosis' renders of mistaken programs are not)
            calls.append(scene)
        return real(scene, *args, **kwargs)

    monkeypatch.setattr(module, "render", counting)
    pytester.renders = calls
    # everything the plugin writes must go where it is told: an empty temporary folder shows it
    tmp = pytester.path.parent / f"{pytester.path.name}-systemp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    pytester.systemp = tmp
    return pytester


def _run(pytester, *args):
    """An in-process inner session, without hypothesis' plugin (it would import hypothesis anew each
    time: pytester restores ``sys.modules`` after a run) or the cache."""
    return pytester.runpytest("-p", "no:hypothesispytest", "-p", "no:cacheprovider", *args)


def _test_file(suite, body: str, name: str = "test_gpu"):
    return suite.makepyfile(**{name: "import numpy as np\nfrom pathlib import Path\nHERE = Path(__file__).parent\n" + body})


PASSING = f"""
def test_view(softraster_check):
    softraster_check(str(HERE / "good.png"), "{VIEW}", width=160, height=90)
"""


def test_options_appear_in_help(pytester):
    out = pytester.runpytest("--help").stdout.str()
    for option in ("--softraster-generate", "--softraster-baseline-dir", "--softraster-results-dir", "--softraster-summary",
                   "--softraster-strict", "softraster_strict", "--softraster-backend"):
        assert option in out


def test_generate_stores_the_reference_and_later_runs_load_it(suite):
    _test_file(suite, PASSING)
    _run(suite, "--softraster-generate").assert_outcomes(passed=1)
    assert len(suite.renders) == 1
    stem = suite.path / "baseline" / "test_gpu" / "test_view"
    png, npz = stem.with_suffix(".png"), stem.with_suffix(".npz")
    assert png.is_file() and npz.is_file()
    with np.load(npz) as data:
        meta = json.loads(str(data["meta"]))
        assert data["lower"].shape == (90, 160, 3) and data["reason"].shape == (90, 160)
    assert meta["softraster_version"] == softraster.__version__ and len(meta["scene_hash"]) == 64

    result = _run(suite)
    result.assert_outcomes(passed=1)
    assert len(suite.renders) == 1  # loaded, not rendered again
    result.stdout.fnmatch_lines(["*1 image check: 1 passed, 0 failed; references: 1 stored, 0 generated, 0 stale*"])
    # regenerating an unchanged reference writes the same bytes (no churn under version control)
    before = png.read_bytes(), npz.read_bytes()
    _run(suite, "--softraster-generate").assert_outcomes(passed=1)
    assert (png.read_bytes(), npz.read_bytes()) == before


def test_the_backend_option_chooses_who_computes_the_reference_and_its_bounds(suite):
    """numba by default, numpy with --softraster-backend numpy: the same stored bits."""
    _test_file(suite, PASSING)
    npz = suite.path / "baseline" / "test_gpu" / "test_view.npz"
    stored = {}
    for option in ((), ("--softraster-backend", "numpy")):
        _run(suite, "--softraster-generate", *option).assert_outcomes(passed=1)
        with np.load(npz) as data:
            meta = json.loads(str(data["meta"]))
            stored[meta["renderer"]] = [data[k].copy() for k in ("lower", "upper", "reason")]
    assert sorted(stored) == ["softraster numba", "softraster numpy"]
    for a, b in zip(stored["softraster numba"], stored["softraster numpy"]):
        np.testing.assert_array_equal(a, b)


def test_without_a_stored_reference_the_check_renders_and_says_how_to_store(suite):
    _test_file(suite, PASSING)
    result = _run(suite)
    result.assert_outcomes(passed=1)
    assert len(suite.renders) == 1 and not (suite.path / "baseline").exists()
    result.stdout.fnmatch_lines(["*1 rendered (none stored)*", "*--softraster-generate to store the references*"])


def test_a_new_version_makes_the_stored_reference_stale(suite, monkeypatch):
    _test_file(suite, PASSING)
    _run(suite, "--softraster-generate").assert_outcomes(passed=1)
    made_by = softraster.__version__
    monkeypatch.setattr(softraster, "__version__", "99.0")
    result = _run(suite)
    result.assert_outcomes(passed=1, warnings=1)
    assert len(suite.renders) == 2  # rendered afresh
    result.stdout.fnmatch_lines([
        "*1 stored reference is stale (rendered afresh):*",
        f"*test_view: it was made by softraster {made_by}, this is 99.0*",
        "*run pytest with --softraster-generate to store them again*",
    ])
    result.stdout.fnmatch_lines(["*test_gpu.py:6: StaleReferenceWarning: the stored reference *test_view.png is stale*"])


def test_a_changed_scene_makes_the_stored_reference_stale(suite):
    _test_file(suite, PASSING)
    _run(suite, "--softraster-generate").assert_outcomes(passed=1)
    # the same picture drawn from a soup: another scene (other arrays), so another hash
    _test_file(suite, PASSING.replace("height=90)", "height=90, mode='soup')"))
    result = _run(suite)
    result.assert_outcomes(passed=1, warnings=1)
    result.stdout.fnmatch_lines(["*test_view: the scene changed (stored hash *"])
    _run(suite, "--softraster-generate").assert_outcomes(passed=1)
    _run(suite).stdout.fnmatch_lines(["*1 stored, 0 generated, 0 stale*"])


def _stored_by(suite, result) -> list[str]:
    """The arguments after ``pytest`` of the one 'Store it with:' command in the failure's
    report in ``result``'s output (the short summary's ``FAILED`` line repeats the message,
    cut to the terminal's width, or whole where pytest sees ``CI`` set)."""
    import shlex

    (line,) = [line for line in result.stdout.lines
               if "Store it with: pytest " in line and not line.startswith("FAILED ")]
    return shlex.split(line.split("Store it with: pytest ", 1)[1])


def test_strict_fails_a_missing_reference_naming_the_command_that_stores_it(suite):
    _test_file(suite, PASSING)
    result = _run(suite, "--softraster-strict")
    result.assert_outcomes(failed=1)
    assert len(suite.renders) == 1  # still checked against a fresh render
    result.stdout.fnmatch_lines([
        "test_gpu.py:6: no stored reference for this check (*baseline/test_gpu/test_view.png and .npz); "
        "--softraster-strict makes that a failure. Store it with: pytest --softraster-generate *test_gpu.py::test_view",
        "*1 image check: 0 passed, 1 failed; references: 0 stored, 0 generated, 0 stale, 1 rendered (none stored)*",
        "--softraster-strict: that check fails for want of an up-to-date stored reference",
    ])
    command = _stored_by(suite, result)
    assert command == ["--softraster-generate", f"{suite.path / 'test_gpu.py'}::test_view"]
    _run(suite, *command).assert_outcomes(passed=1)  # the command named stores it ...
    _run(suite, "--softraster-strict").assert_outcomes(passed=1)  # ... and strict is content


def test_strict_from_the_ini_fails_a_stale_reference_and_keeps_the_images_verdict(suite):
    _test_file(suite, f"""
def test_view(softraster_check):
    softraster_check(str(HERE / "bad.png"), "{VIEW}", width=160, height=90)
""")
    folder = suite.path / "refs"
    _run(suite, "--softraster-generate", f"--softraster-baseline-dir={folder}").assert_outcomes(failed=1)
    _test_file(suite, PASSING.replace("height=90)", "height=90, mode='soup')").replace("good.png", "bad.png"))
    suite.makeini("[pytest]\nsoftraster_strict = true\n")
    result = _run(suite, f"--softraster-baseline-dir={folder}")
    result.assert_outcomes(failed=1)  # no StaleReferenceWarning: a failure instead
    result.stdout.fnmatch_lines([
        "test_gpu.py:6: the stored reference *refs/test_gpu/test_view.png is stale: the scene changed (stored hash *; "
        "--softraster-strict makes that a failure. Store it with: pytest --softraster-generate "
        f"--softraster-baseline-dir {folder} *test_gpu.py::test_view",
        f"{VIEW} (160x90): * pixels no correct implementation produces; first at x=*, y=*",
        "likely cause: the sRGB encode is missing *",
        "report: *.softraster-results/test_gpu.test_view/index.html",
    ])
    assert "StaleReferenceWarning" not in result.stdout.str()
    assert _stored_by(suite, result)[:3] == ["--softraster-generate", "--softraster-baseline-dir", str(folder)]
    suite.makeini("[pytest]\nsoftraster_strict = false\n")
    _run(suite, f"--softraster-baseline-dir={folder}").assert_outcomes(failed=1, warnings=1)  # stale: a warning again


def test_strict_leaves_a_hypothesis_tests_examples_alone(suite):
    _test_file(suite, f"""
from hypothesis import given, settings, strategies as st

@settings(max_examples=3, deadline=None, database=None)
@given(st.just("good"))
def test_examples(softraster_check, which):
    softraster_check(str(HERE / (which + ".png")), "{VIEW}", width=160, height=90)
""")
    result = suite.runpytest("-p", "no:cacheprovider", "--softraster-strict")
    result.assert_outcomes(passed=1)  # its examples store nothing, so none is missing
    assert "--softraster-strict:" not in result.stdout.str()


def test_an_edited_baseline_png_is_stale(suite):
    _test_file(suite, PASSING)
    _run(suite, "--softraster-generate")
    png = suite.path / "baseline" / "test_gpu" / "test_view.png"
    img = image_under_test(png)[1].copy()
    img[0, 0] ^= 1
    save_png(png, img, overwrite=True)
    _run(suite).stdout.fnmatch_lines(["*test_view.png was changed after it was stored*"])


def test_a_failing_check_is_short_and_writes_one_report_folder(suite):
    _test_file(suite, f"""
def test_view(softraster_check):
    softraster_check(str(HERE / "bad.png"), "{VIEW}", width=160, height=90)

def test_good(softraster_check):
    softraster_check(str(HERE / "good.png"), "{VIEW}", width=160, height=90)
""")
    result = _run(suite)
    result.assert_outcomes(passed=1, failed=1)
    out = result.stdout.str()
    result.stdout.fnmatch_lines([
        f"test_gpu.py:6: {VIEW} (160x90): * pixels no correct implementation produces; first at x=*, y=*",
        "FAIL: * pixels differ (*unexplained *",
        "likely cause: the sRGB encode is missing *; explains 100.0 % of unexplained pixels",
        "report: *.softraster-results/test_gpu.test_view/index.html",
        "*1 passed, 1 failed*",
        "failed: test_gpu.py::test_view: report *.softraster-results/test_gpu.test_view/index.html",
    ])
    assert "def " not in out.split("FAILURES")[1].split("short test summary")[0]  # no source listing
    results = suite.path / ".softraster-results"
    assert sorted(p.name for p in results.iterdir() if p.is_dir()) == ["test_gpu.test_view"]
    report = json.loads((results / "test_gpu.test_view" / "report.json").read_text())
    assert report["ok"] is False and report["counts"]["unexplained"] > 0
    assert list(suite.systemp.iterdir()) == []
    # the next session replaces the folder: the failure is gone with its cause
    _test_file(suite, PASSING)
    _run(suite).assert_outcomes(passed=1)
    assert not results.exists()


def test_long_tracebacks_stay_available(suite):
    _test_file(suite, f"""
def test_view(softraster_check):
    softraster_check(str(HERE / "bad.png"), "{VIEW}", width=160, height=90)
""")
    out = _run(suite, "--tb=long").stdout.str()
    assert "def test_view(softraster_check):" in out and "ReferenceMismatch" in out


def test_summary_lists_every_check_with_thumbnails_and_report_links(suite):
    _test_file(suite, f"""
import pytest

@pytest.mark.parametrize("which", ["good", "bad"])
def test_view(softraster_check, which):
    softraster_check(str(HERE / (which + ".png")), "{VIEW}", width=160, height=90)
""")
    results = suite.path / "out"
    result = _run(suite, "--softraster-summary=html,json", f"--softraster-results-dir={results}")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines([f"*summary: {results / 'summary.json'}", f"*summary: {results / 'summary.html'}"])
    data = json.loads((results / "summary.json").read_text())
    assert data["totals"] == {"checks": 2, "passed": 1, "failed": 1, "reference_rendered": 2}
    bad, good = data["checks"]  # failed first
    assert (bad["test"], bad["status"], good["status"]) == ("test_gpu.py::test_view[bad]", "failed", "passed")
    assert bad["counts"]["unexplained"] > 0 and good["counts"]["unexplained"] == 0
    assert good["report"] is None and (results / bad["report"]).is_file()
    assert bad["diagnosis"][0].startswith("likely cause: the sRGB encode is missing") and good["diagnosis"] is None
    for check in (bad, good):
        assert (results / check["thumbnail"]).is_file()
    assert (results / bad["classes_thumbnail"]).is_file()
    page = (results / "summary.html").read_text()
    for s in ("test_gpu.py::test_view[bad]", "test_gpu.py::test_view[good]", f"href='{bad['report']}'",
              f"src='{good['thumbnail']}'", "1 failed</span> of 2", "likely cause: the sRGB encode is missing"):
        assert s in page


def test_rgba_readbacks_bottom_up_and_scene_files(suite):
    (suite.path / "cyl.toml").write_text("""
[scene]
width = 160
height = 90
[camera]
theta_degrees = 60
radius = 20
[[mesh]]
name = "c"
cylinder = { subdivs = 128, color = [0.4, 0.4, 0.4], pre_transform = [{ scale = [8, 2, 2] }, { rotate_z = 90 }] }
[[draw]]
mesh = "c"
""")
    _test_file(suite, f"""
import softraster as sr
from softraster.figures import figure_scene
from softraster.testing import assert_matches_reference

def rgba_bottom_up():
    rgb = np.load(HERE / "good.npy")
    return np.concatenate([rgb, np.full(rgb.shape[:2] + (1,), 255, np.uint8)], axis=2)[::-1]

def test_rgba_readback(softraster_check):
    softraster_check(rgba_bottom_up(), "{VIEW}", width=160, height=90, origin="lower")

def test_scene_object_and_file(softraster_check):
    softraster_check(np.load(HERE / "good.npy"), figure_scene("{VIEW}", width=160, height=90), name="object")
    softraster_check(str(HERE / "good.png"), str(HERE / "cyl.toml"), name="file")

def test_function_in_a_session():
    assert_matches_reference(rgba_bottom_up(), "{VIEW}", width=160, height=90, origin="lower")

def test_not_flipped_fails(softraster_check):
    softraster_check(rgba_bottom_up(), "{VIEW}", width=160, height=90)
""")
    result = _run(suite, "--softraster-generate", "--softraster-summary=json")
    result.assert_outcomes(passed=3, failed=1)
    baseline = suite.path / "baseline" / "test_gpu"
    assert sorted(p.name for p in baseline.glob("*.npz")) == [
        "test_function_in_a_session.npz", "test_not_flipped_fails.npz", "test_rgba_readback.npz",
        "test_scene_object_and_file-file.npz", "test_scene_object_and_file-object.npz"]
    scenes = {c["name"] or c["test"].split("::")[1]: c["scene"]
              for c in json.loads((suite.path / ".softraster-results" / "summary.json").read_text())["checks"]}
    assert scenes == {"object": "Scene", "file": str(suite.path / "cyl.toml"), "test_rgba_readback": VIEW,
                      "test_function_in_a_session": VIEW, "test_not_flipped_fails": VIEW}
    renders = len(suite.renders)
    _run(suite).assert_outcomes(passed=3, failed=1)
    assert len(suite.renders) == renders  # all five from the stored references, the failing one too


def test_two_unnamed_checks_in_one_test_are_refused(suite):
    _test_file(suite, f"""
def test_view(softraster_check):
    softraster_check(str(HERE / "good.png"), "{VIEW}", width=160, height=90)
    softraster_check(str(HERE / "good.png"), "{VIEW}", width=160, height=90)
""")
    result = _run(suite)
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*this test already made a check named None: give each check in one test its own name=*"])


def test_bad_input_is_named_before_rendering(suite):
    _test_file(suite, f"""
import pytest

def test_size(softraster_check):
    with pytest.raises(ValueError, match="{VIEW}: the image is 160x90 but the scene renders at 320x180 .*with width=160, height=90$"):
        softraster_check(str(HERE / "good.png"), "{VIEW}", width=320, height=180)

def test_sheet(softraster_check):
    with pytest.raises(ValueError, match="'fig2' is a sheet of several views; check one view at a time: fig2-default"):
        softraster_check(str(HERE / "good.png"), "fig2")

def test_typo(softraster_check):
    with pytest.raises(ValueError, match="unknown scene 'fig2-tpo' .did you mean 'fig2-top'"):
        softraster_check(str(HERE / "good.png"), "fig2-tpo")
""")
    _run(suite).assert_outcomes(passed=3)
    assert suite.renders == []


def test_a_results_folder_of_the_users_is_never_replaced(suite):
    _test_file(suite, PASSING)
    mine = suite.path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    result = _run(suite, f"--softraster-results-dir={mine}")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*holds files that softraster did not write*"])
    assert (mine / "notes.txt").read_text() == "keep"
    bad = _run(suite, "--softraster-summary=htm")
    bad.stderr.fnmatch_lines(["*--softraster-summary=htm: expected html, json or html,json, got htm*"])
    _run(suite, "--softraster-baseline-dir=good.png").stderr.fnmatch_lines(["*good.png is a file, not a folder*"])


def test_a_baseline_folder_keeps_the_test_files_path(suite):
    suite.mkpydir("sub")
    _test_file(suite, PASSING.replace('HERE / "good.png"', 'HERE.parent / "good.png"'), name="sub/test_deep")
    _run(suite, "--softraster-generate", "--softraster-baseline-dir=refs").assert_outcomes(passed=1)
    assert (suite.path / "refs" / "sub" / "test_deep" / "test_view.npz").is_file()
    _run(suite, "--softraster-baseline-dir=refs").stdout.fnmatch_lines(["*1 stored*"])


# ---- the image argument ----------------------------------------------------------------------


def test_image_under_test_drops_opaque_alpha_and_flips_bottom_up_rows():
    rgb = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    rgba = np.concatenate([rgb, np.full((4, 5, 1), 255, np.uint8)], axis=2)
    np.testing.assert_array_equal(image_under_test(rgba)[1], rgb)
    np.testing.assert_array_equal(image_under_test(rgba[::-1], origin="lower")[1], rgb)


def test_image_under_test_names_the_first_transparent_pixel():
    rgba = np.full((4, 5, 4), 255, np.uint8)
    rgba[2, 3, 3] = 0
    rgba[3, 1, 3] = 7
    with pytest.raises(ValueError, match=r"alpha is not opaque at pixel x=3, y=2, alpha 0 \(2 such pixels"):
        image_under_test(rgba)
    # bottom-up: array row 2 is image row 1; the first in image order is array row 3 (image row 0)
    with pytest.raises(ValueError, match=r"x=1, y=0 \(array row 3 of the bottom-up input\), alpha 7"):
        image_under_test(rgba, origin="lower")


def test_image_under_test_reads_rgba_pngs_and_refuses_other_arrays(tmp_path):
    rgba = np.full((3, 4, 4), 255, np.uint8)
    rgba[1, 2] = (10, 20, 30, 128)
    save_rgba = tmp_path / "a.png"
    from PIL import Image

    Image.fromarray(rgba).save(save_rgba)
    with pytest.raises(ValueError, match=r"a.png: alpha is not opaque at pixel x=2, y=1, alpha 128"):
        image_under_test(save_rgba)
    with pytest.raises(ValueError, match=r"expected uint8 pixels, got dtype float32"):
        image_under_test(np.zeros((3, 4, 3), np.float32))
    with pytest.raises(ValueError, match=r"expected shape \(H, W, 3\) or \(H, W, 4\), got \(3, 4\)"):
        image_under_test(np.zeros((3, 4), np.uint8))
    with pytest.raises(ValueError, match="origin: expected 'upper'"):
        image_under_test(np.zeros((3, 4, 3), np.uint8), origin="bottom")


def test_outside_pytest_the_function_reports_beside_the_caller(tmp_path, monkeypatch, images):
    from softraster.testing import assert_matches_reference, reference

    monkeypatch.setattr(reference, "_SESSIONS", [])  # as in a script: no pytest session to route through
    monkeypatch.chdir(tmp_path)
    good, bad = images
    assert assert_matches_reference(good, VIEW, **SIZE).ok
    with pytest.raises(reference.ReferenceMismatch, match=r"report: crosscheck-fig2-top/index.html$") as info:
        assert_matches_reference(bad, VIEW, **SIZE)
    assert info.value.result.unexplained == 160 * 90 and (tmp_path / "crosscheck-fig2-top" / "report.json").is_file()


def test_a_hypothesis_test_keeps_one_report_of_its_last_failing_example(suite):
    _test_file(suite, f"""
from hypothesis import given, settings, strategies as st

@settings(max_examples=20, deadline=None, database=None)
@given(st.sampled_from(["good", "bad"]))
def test_examples(softraster_check, which):
    softraster_check(str(HERE / (which + ".png")), "{VIEW}", width=160, height=90)
""")
    result = suite.runpytest("-p", "no:cacheprovider", "--softraster-generate", "--softraster-summary=json")
    result.assert_outcomes(failed=1)
    out = result.stdout.str()
    assert "FailedHealthCheck" not in out
    result.stdout.fnmatch_lines(["report: *", "* test_examples(", "*which='bad',"])  # hypothesis' note kept
    result.stdout.fnmatch_lines(["*1 hypothesis test (every example rendered)*",
                                 "failed: test_gpu.py::test_examples: report *test_gpu.test_examples/index.html",
                                 "  likely cause: the sRGB encode is missing *"])
    results = suite.path / ".softraster-results"
    assert sorted(p.name for p in results.iterdir() if p.is_dir()) == ["test_gpu.test_examples", "thumbnails"]
    report = json.loads((results / "test_gpu.test_examples" / "report.json").read_text())
    assert report["counts"]["unexplained"] == 160 * 90  # the bad image's report, written once at the end
    (check,) = json.loads((results / "summary.json").read_text())["checks"]
    assert check["status"] == "failed" and check["reference"] == "example" and check["examples"] >= 2
    assert check["diagnosis"][0].startswith("likely cause: the sRGB encode is missing")
    assert (results / check["classes_thumbnail"]).is_file()  # the thumbnails are the kept (failing) example's
    assert not (suite.path / "baseline").exists()  # generated scenes are not stored
    assert list(suite.systemp.iterdir()) == []


def test_load_baseline_names_what_is_wrong(tmp_path):
    from softraster.testing.baseline import StaleBaseline, baseline_files, load_baseline, save_baseline

    baseline = sys.modules[load_baseline.__module__]  # (pytester's runs above may have re-imported it)

    frame = softraster.render(figure_scene(VIEW, **SIZE), tolerance=True)
    stem = tmp_path / "deep" / "check"
    png, npz = save_baseline(stem, frame.color, frame.covered, frame.tolerance, scene_hash="ab" * 32, version="1.0",
                             label=VIEW, renderer=frame.renderer)
    assert (png, npz) == baseline_files(stem)
    stored = load_baseline(stem, scene_hash="ab" * 32, version="1.0", subpixel_bits=8)
    np.testing.assert_array_equal(stored.color, frame.color)
    np.testing.assert_array_equal(stored.covered, frame.covered)
    for a, b in ((stored.tolerance.lower, frame.tolerance.lower), (stored.tolerance.upper, frame.tolerance.upper),
                 (stored.tolerance.reason, frame.tolerance.reason)):
        np.testing.assert_array_equal(a, b)
    assert load_baseline(tmp_path / "none", scene_hash="ab" * 32, version="1.0", subpixel_bits=8) is None
    with pytest.raises(StaleBaseline, match="its bounds are for 8 sub-pixel bits, the check asks for 4"):
        load_baseline(stem, scene_hash="ab" * 32, version="1.0", subpixel_bits=4)
    with pytest.MonkeyPatch.context() as m:  # the pipeline or the tolerance model edited, the version not bumped
        m.setattr(baseline, "reference_code_sha256", lambda: "cd" * 32)
        with pytest.raises(StaleBaseline, match="the reference's code changed since it was stored"):
            load_baseline(stem, scene_hash="ab" * 32, version="1.0", subpixel_bits=8)
    npz.write_bytes(b"not a zip")
    with pytest.raises(StaleBaseline, match=r"check.npz is not a readable baseline"):
        load_baseline(stem, scene_hash="ab" * 32, version="1.0", subpixel_bits=8)
    npz.unlink()
    with pytest.raises(StaleBaseline, match="only one of check.png and check.npz exists"):
        load_baseline(stem, scene_hash="ab" * 32, version="1.0", subpixel_bits=8)


def test_reference_code_names_files_of_the_package():
    """The hash skips nothing silently: every entry exists, and every Numba module (the default
    reference's backend) is hashed."""
    from pathlib import Path

    from softraster.testing.baseline import REFERENCE_CODE

    root = Path(softraster.__file__).parent
    assert [name for name in REFERENCE_CODE if not (root / name).exists()] == []
    numba_files = {f.relative_to(root).as_posix() for f in (root / "backends").glob("numba_*.py")}
    assert numba_files and numba_files <= set(REFERENCE_CODE)


RENDER_A_REFERENCE = """
import sys
from softraster.figures import figure_scene
from softraster.testing.reference import render_reference
scene = figure_scene("fig2-default", width=32, height=18)
render_reference(scene, 8, "numba"), render_reference(scene, 8, "numpy")
print("\\n".join(m.__file__ for name, m in sys.modules.items() if name.split(".")[0] == "softraster"))
"""


def test_every_module_a_reference_is_rendered_with_is_hashed_or_named_as_not_shaping_it():
    """A module that joins the reference's rendering (in a fresh process, by either backend,
    bounds included) must be put in REFERENCE_CODE, or in NOT_REFERENCE_CODE by decision."""
    from pathlib import Path

    from softraster.testing.baseline import NOT_REFERENCE_CODE, REFERENCE_CODE

    root = Path(softraster.__file__).parent
    out = subprocess.run([sys.executable, "-c", RENDER_A_REFERENCE], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    loaded = {Path(f).relative_to(root).as_posix() for f in out.stdout.split()}
    assert {"backends/numba_kernels.py", "tolerance.py", "frame.py"} <= loaded

    def listed(name):
        return any(name == entry or name.startswith(entry + "/") for entry in REFERENCE_CODE + NOT_REFERENCE_CODE)

    assert sorted(name for name in loaded if not listed(name)) == []
    assert not set(REFERENCE_CODE) & set(NOT_REFERENCE_CODE)

def test_help_leaves_the_last_results_alone(suite):
    results = suite.path / ".softraster-results"
    results.mkdir()
    (results / ".softraster-results").write_text("")
    (results / "summary.json").write_text("{}")
    _run(suite, "--help")
    assert (results / "summary.json").is_file()  # only a session replaces them
    _test_file(suite, PASSING)
    _run(suite).assert_outcomes(passed=1)
    assert not results.exists()



def test_file_names_of_checks_stay_apart():
    from softraster.testing.session import safe_name

    assert safe_name("test_view[fig2-top]-lit") == "test_view[fig2-top]-lit"  # clean names are kept
    names = {safe_name(t) for t in ("test_x[a b]", "test_x[a/b]", "test_x[a_b]", "x" * 400, "x" * 401)}
    assert len(names) == 5 and all(len(n) <= 150 and "/" not in n for n in names)


def test_under_xdist_the_summary_has_every_workers_checks(suite):
    pytest.importorskip("xdist")
    _test_file(suite, f"""
import pytest

@pytest.mark.parametrize("which", ["good", "bad", "good", "bad"])
def test_view(softraster_check, which):
    softraster_check(str(HERE / (which + ".png")), "{VIEW}", width=160, height=90)
""")
    result = _run(suite, "-n", "2", "--softraster-summary=json")
    result.assert_outcomes(passed=2, failed=2)
    result.stdout.fnmatch_lines(["*4 image checks: 2 passed, 2 failed*"])
    results = suite.path / ".softraster-results"
    data = json.loads((results / "summary.json").read_text())
    assert data["totals"]["checks"] == 4 and sorted({c["test"] for c in data["checks"]}) == [
        f"test_gpu.py::test_view[{p}]" for p in ("bad0", "bad1", "good0", "good1")]
    assert sorted(p.name for p in results.iterdir() if p.is_dir()) == [
        "test_gpu.test_view[bad0]", "test_gpu.test_view[bad1]", "thumbnails"]
