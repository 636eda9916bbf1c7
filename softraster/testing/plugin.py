"""softraster's pytest plugin: check a GPU's images against the reference in a test suite.

Installed with softraster (the ``pytest11`` entry point ``softraster``); nothing to enable.
A test takes the ``softraster_check`` fixture::

    def test_my_renderer(softraster_check):
        softraster_check(my_readback(), "fig2-top", origin="lower")

(``softraster.testing.assert_matches_reference`` does the same inside a session.) Options::

    --softraster-generate           render every checked reference and store it
    --softraster-baseline-dir=DIR   where stored references live (default: baseline/ beside each test file)
    --softraster-results-dir=DIR    this session's reports (default: ROOTDIR/.softraster-results)
    --softraster-summary=html,json  one page / file for the session with every check
    --softraster-backend=numpy      references and bounds by the NumPy definition (default: numba, the same bits)
    --softraster-strict             a missing or stale stored reference fails its check
                                    (or, in an ini file: softraster_strict = true)

The work is done by :class:`softraster.testing.session.CheckSession`; this module wires it
to pytest: the options, the session's start and end, the test now running, the fixture, and a
failure report of a few lines (the message, where in the test) instead of a traceback.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from . import reference
from .reference import ReferenceMismatch
from .session import CheckSession, NoStoredReference

_SESSION = pytest.StashKey[CheckSession]()
RESULTS_DIR = ".softraster-results"


def pytest_addoption(parser):
    group = parser.getgroup("softraster", "softraster: check rendered images against the reference (softraster_check fixture)")
    group.addoption("--softraster-generate", action="store_true",
                    help="render the reference of every image check and store it (PNG + compressed bounds, with "
                    "the scene's content hash and the softraster version) in the baseline folder; later runs load "
                    "it instead of rendering while the scene and the version are unchanged")  # fmt: skip
    group.addoption("--softraster-baseline-dir", metavar="DIR", type=Path,
                    help="where stored references live: DIR/<test file's path>/<test>.png/.npz "
                    "(default: a baseline/ folder beside each test file)")  # fmt: skip
    group.addoption("--softraster-results-dir", metavar="DIR", type=Path,
                    help=f"this session's results: one folder per failing check with its report, thumbnails and the "
                    f"summary; replaced at each session start (default: ROOTDIR/{RESULTS_DIR})")  # fmt: skip
    group.addoption("--softraster-strict", action="store_true",
                    help="fail a check whose stored reference is missing or stale (it is still checked against a "
                    "fresh render), naming the command that stores it; for CI, where references should be "
                    "committed. Also the ini setting softraster_strict")  # fmt: skip
    parser.addini("softraster_strict", type="bool", default=False,
                  help="softraster: fail a check whose stored reference is missing or stale (as --softraster-strict)")
    group.addoption("--softraster-backend", choices=("numba", "numpy"), default="numba",
                    help="renders references and their bounds: numba (default: the same bits as the NumPy "
                    "definition, compiled) or numpy (the definition itself, slower)")  # fmt: skip
    group.addoption("--softraster-summary", metavar="FORMATS", default="",
                    help="write summary.html and/or summary.json into the results folder: every check with its "
                    "status, counts, thumbnails and a link to its report (html, json or html,json)")  # fmt: skip


def pytest_configure(config):
    from .summary import parse_formats

    opt = config.option
    try:
        formats = parse_formats(opt.softraster_summary) if opt.softraster_summary else ()
    except ValueError as exc:
        raise pytest.UsageError(str(exc)) from None
    session = CheckSession(config.rootpath, opt.softraster_results_dir or config.rootpath / RESULTS_DIR,
                           opt.softraster_baseline_dir, opt.softraster_generate, formats, opt.softraster_backend,
                           strict=opt.softraster_strict or config.getini("softraster_strict"))
    config.stash[_SESSION] = session
    reference._SESSIONS.append(session)


def pytest_sessionstart(session):
    """Replace the previous session's results (not on ``--help``, which configures but runs no session)."""
    if hasattr(session.config, "workerinput"):  # under pytest-xdist, only the controller clears the folder
        return
    try:
        session.config.stash[_SESSION].start()
    except ValueError as exc:
        raise pytest.UsageError(str(exc)) from None


def pytest_unconfigure(config):
    session = config.stash.get(_SESSION, None)
    if session is not None and session in reference._SESSIONS:
        reference._SESSIONS.remove(session)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    session = item.config.stash[_SESSION]
    examples = bool(getattr(getattr(item, "obj", None), "is_hypothesis_test", False))  # hypothesis' @given marks it
    session.current = (item.nodeid, Path(item.path), examples)
    try:
        yield
    finally:
        session.current = None
        session.end_test()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A failed check reports its message and the test's line, not the code around it
    (``--tb=long`` or ``native`` still shows the whole traceback)."""
    outcome = yield
    report = outcome.get_result()
    excinfo = call.excinfo
    if (excinfo is None or not excinfo.errisinstance((ReferenceMismatch, NoStoredReference))
            or item.config.option.tbstyle in ("long", "native")):
        return
    here = [e for e in excinfo.traceback if Path(e.path) == Path(item.path)]
    where = f"{item.location[0]}:{here[-1].lineno + 1}" if here else item.location[0]
    notes = "".join(f"\n{note}" for note in getattr(excinfo.value, "__notes__", ()))  # hypothesis' falsifying example
    report.longrepr = f"{where}: {excinfo.value}{notes}"


def pytest_sessionfinish(session):
    config = session.config
    checks = config.stash.get(_SESSION, None)
    if checks is None:
        return
    if hasattr(config, "workeroutput"):  # a pytest-xdist worker: its records go to the controller
        config.workeroutput["softraster_records"] = [r.to_dict() for r in checks.records]
    else:
        checks.finish()


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """pytest-xdist's controller: take a finished worker's records, for the summary."""
    checks = node.config.stash.get(_SESSION, None)
    if checks is not None:
        checks.add_records(getattr(node, "workeroutput", {}).get("softraster_records", []))


def pytest_terminal_summary(terminalreporter, config):
    checks = config.stash.get(_SESSION, None)
    lines = checks.terminal_lines() if checks is not None else []
    if lines:
        terminalreporter.section("softraster")
        for line in lines:
            terminalreporter.write_line(line)


@pytest.fixture(scope="session")  # it holds no per-test state: hypothesis' @given may take it
def softraster_check(request):
    """``softraster_check(image, scene, name=None, *, origin="upper", subpixel_bits=8, max_unexplained=0,
    width=None, height=None, mode=None) -> CrosscheckResult``.

    Fails the test unless ``image`` is a correct rendering of ``scene``:

    * ``image``: an (H, W, 3) or (H, W, 4) uint8 array (alpha must be opaque) or a PNG path;
      ``origin="lower"`` for ``glReadPixels`` output (row 0 at the bottom);
    * ``scene``: a ``softraster.Scene``, a figure view name (``"fig3-lit-front"``, as
      ``softraster scenes`` lists) or a ``.toml`` scene file; ``width``, ``height`` and
      ``mode`` size a figure or scene file as the CLI's options do;
    * ``name``: tells several checks in one test apart (it names their stored references).

    The reference comes from the stored baseline where it is up to date (see
    ``--softraster-generate``); a failure names the counts, the likely cause and the report.
    """
    session = request.config.stash[_SESSION]

    def check(image, scene, name=None, **options):
        __tracebackhide__ = True
        return session.check(image, scene, name=name, **options)

    return check
