"""Shared fixtures.

``gl_ctx``: one standalone OpenGL context (moderngl, EGL) for the whole session, so the GL
tests pay for context creation once; tests that need GL take it and are marked
``@pytest.mark.gl``. Where no context can be had they skip, except in CI: with
``SOFTRASTER_REQUIRE_GL=1`` a skipped GL test is reported as a failure, because CI is where
the independent check must actually run (a silently skipped oracle checks nothing).

``dask``-marked tests (a two-worker ``LocalCluster``) skip where ``dask.distributed`` is not
installed, except where ``CI=true`` or ``SOFTRASTER_REQUIRE_DASK=1``: there the skip fails too.
"""

from __future__ import annotations

import os

import pytest

REQUIRE_GL = "SOFTRASTER_REQUIRE_GL"
REQUIRE_DASK = "SOFTRASTER_REQUIRE_DASK"


def gl_required() -> bool:
    """``SOFTRASTER_REQUIRE_GL=1``: GL tests may not skip (CI sets it)."""
    return os.environ.get(REQUIRE_GL) == "1"


def dask_required() -> bool:
    """``SOFTRASTER_REQUIRE_DASK=1`` or ``CI=true``: Dask tests may not skip."""
    return os.environ.get(REQUIRE_DASK) == "1" or os.environ.get("CI", "").lower() == "true"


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


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under ``SOFTRASTER_REQUIRE_GL=1``, turn the skip of a ``gl``-marked test into a failure
    (and likewise a ``dask``-marked test's where :func:`dask_required`).

    Covers every way a GL test can skip (the fixture, ``pytest.skip`` in the test, a missing
    asset, ``skipif``), in whichever phase it happens; expected failures are left alone.
    """
    outcome = yield
    report = outcome.get_result()
    if not report.skipped or hasattr(report, "wasxfail"):
        return
    for marker, required, why in (("gl", gl_required, f"{REQUIRE_GL}=1"), ("dask", dask_required, f"CI or {REQUIRE_DASK}=1")):
        if required() and item.get_closest_marker(marker):
            reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
            report.outcome = "failed"
            report.longrepr = f"{why} but this {marker} test skipped: {reason}"
