"""Shared fixtures.

``gl_ctx``: one standalone OpenGL context (moderngl, EGL) for the whole session, so the GL
tests pay for context creation once; tests that need GL take it and are marked
``@pytest.mark.gl``. Where no context can be had they skip, except in CI: with
``SOFTRASTER_REQUIRE_GL=1`` a skipped GL test is reported as a failure, because CI is where
the independent check must actually run (a silently skipped oracle checks nothing).

``browser``: a headless Chromium (``tests/_browser.py``) for the tests of the HTML report,
marked ``@pytest.mark.browser``; they skip where none is installed, except under
``SOFTRASTER_REQUIRE_BROWSER=1`` (CI), the same way.

``dask``-marked tests (a two-worker ``LocalCluster``) skip where ``dask.distributed`` is not
installed, except under ``SOFTRASTER_REQUIRE_DASK=1`` or ``CI=true``: the test extra brings
it, so wherever CI runs the Dask tests must run.
"""

from __future__ import annotations

import os

import pytest

REQUIRE_GL = "SOFTRASTER_REQUIRE_GL"


def pytest_addoption(parser):
    parser.addoption("--fuzz-minutes", type=float, default=0.0, metavar="N",
                     help="tests/test_fuzz.py: the long mode, N minutes over all targets (at least 10,000 inputs each), "
                          "printing the counts of every outcome; default: a short deterministic sample")  # fmt: skip
REQUIRE_BROWSER = "SOFTRASTER_REQUIRE_BROWSER"
REQUIRE_DASK = "SOFTRASTER_REQUIRE_DASK"
#: marker -> the variable that, set to 1, makes a skip of a test so marked a failure
REQUIRED_BY = {"gl": REQUIRE_GL, "browser": REQUIRE_BROWSER, "dask": REQUIRE_DASK}
#: markers whose skip fails wherever ``CI=true`` too (what they need comes with the test extra)
REQUIRED_IN_CI = ("dask",)


def required(marker: str) -> bool:
    """May a test marked ``marker`` not skip here? (see the module docs)"""
    return os.environ.get(REQUIRED_BY[marker]) == "1" or (marker in REQUIRED_IN_CI and os.environ.get("CI", "").lower() == "true")


@pytest.fixture(scope="session")
def gl_ctx():
    """A standalone OpenGL 4.3 context (``moderngl.Context``), released at the end."""
    from softraster.errors import GLUnavailableError
    from softraster.gl_context import create_context

    try:
        ctx = create_context()
    except GLUnavailableError as exc:
        pytest.skip(f"no OpenGL 4.3 context: {exc}")
    yield ctx
    ctx.release()


@pytest.fixture(scope="session")
def browser(tmp_path_factory):
    """One headless Chromium page (``tests/_browser.Browser``) for the whole session."""
    from _browser import Browser, find_chromium

    executable = find_chromium()
    if executable is None:
        pytest.skip("no Chromium on PATH (Debian: apt-get install chromium)")
    with Browser(executable, tmp_path_factory.mktemp("chromium-profile")) as b:
        yield b


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under ``SOFTRASTER_REQUIRE_GL=1`` (``..._BROWSER=1``, ``..._DASK=1``), turn the skip of a
    ``gl``- (``browser``-, ``dask``-) marked test into a failure.

    Covers every way such a test can skip (the fixture, ``pytest.skip`` in the test, a missing
    asset, ``skipif``), in whichever phase it happens; expected failures are left alone.
    """
    outcome = yield
    report = outcome.get_result()
    if not report.skipped or hasattr(report, "wasxfail"):
        return
    for marker, variable in REQUIRED_BY.items():
        if required(marker) and item.get_closest_marker(marker):
            reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
            report.outcome = "failed"
            why = f"{variable}=1" + (" (or CI=true)" if marker in REQUIRED_IN_CI else "")
            report.longrepr = f"{why} but this {marker} test skipped: {reason}"
            return
