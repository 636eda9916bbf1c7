"""One pytest session's image checks: stored references, the results folder, the records.

:class:`CheckSession` does the work of the pytest plugin (:mod:`softraster.testing.plugin`),
which only wires it to pytest's options, hooks and fixture. Per check it

1. resolves the scene and the image (:mod:`softraster.testing.reference`), refusing an image
   of the wrong size before rendering anything;
2. takes the reference from the check's stored baseline (:mod:`softraster.testing.baseline`)
   while the scene's content hash, the softraster version and the sub-pixel bits match;
   renders it where there is none or it is stale (and with ``generate``, stores it; with
   ``strict``, the check then fails, naming the command that stores it);
3. cross-checks, writes the report of a failing check into its own subfolder of the results
   folder, and records the outcome for the session's summary.

A hypothesis test (``@given``) checks a new scene in each example: there every reference is
rendered and nothing is stored, the examples share one record, and only the last failing
example (the one hypothesis reports) is diagnosed and reported, when the test is over.

Names. A check is named by its test's node id plus the optional ``name`` (several checks in
one test). ``tests/gpu/test_fig.py::TestX::test_view[fig2-top]`` with ``name="lit"`` stores its
baseline as ``tests/gpu/baseline/test_fig/TestX.test_view[fig2-top]-lit.{png,npz}`` (or, with a
baseline folder given, ``DIR/tests/gpu/test_fig/TestX.test_view[fig2-top]-lit.{png,npz}``,
the test file's path relative to the rootdir) and writes its report, if it fails, into
``RESULTS/tests.gpu.test_fig.TestX.test_view[fig2-top]-lit/``.
"""

from __future__ import annotations

import hashlib
import re
import shlex
import shutil
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

from ..wording import plural
from .reference import prepare_check, render_reference

#: the file that marks a folder as a results folder this plugin may replace
MARKER = ".softraster-results"
THUMBNAIL_PX = 160
#: how the reference of a check was had (EXAMPLE: rendered for an example of a hypothesis test)
STORED, GENERATED, STALE, RENDERED, EXAMPLE = "stored", "generated", "stale", "rendered", "example"


class StaleReferenceWarning(UserWarning):
    """A stored reference no longer matches its scene (or this softraster); it was rendered afresh."""


class NoStoredReference(AssertionError):
    """With ``strict``: the check has no stored reference, or a stale one (the message says
    which, and the command that stores it)."""


@dataclass
class CheckRecord:
    """One check's outcome, as the summary shows it (paths relative to the results folder)."""

    test: str
    name: str | None
    key: str
    scene: str
    width: int
    height: int
    status: str  # "passed" or "failed"
    reference: str  # STORED, GENERATED, STALE or RENDERED
    note: str  # why a stored reference was stale
    counts: dict
    summary: str
    seconds: float
    diagnosis: list | None = None  # the diagnosis' lines, for a failed check
    report: str | None = None
    thumbnail: str | None = None
    classes_thumbnail: str | None = None
    examples: int = 1  # checks made under this name: the examples of a hypothesis test

    def to_dict(self) -> dict:
        return asdict(self)


def safe_name(text: str, limit: int = 150) -> str:
    """``text`` as one file name: characters other than letters, digits and ``._-[]=+,`` become
    ``_``, and then (as for a name cut to ``limit``) a short hash of ``text`` is appended, so
    that ``a b`` and ``a/b`` stay apart."""
    s = re.sub(r"[^A-Za-z0-9._\-\[\]=+,]", "_", text).lstrip(".")
    if s != text or len(s) > limit:
        s = s[: limit - 13] + "-" + hashlib.sha256(text.encode()).hexdigest()[:12]
    return s


class CheckSession:
    """The state of one session's checks.

    Parameters
    ----------
    rootdir : Path
        pytest's rootdir: test paths in names are relative to it.
    results_dir : Path
        Replaced at :meth:`start` (only if it is empty or a results folder of this plugin),
        made when the first file is written into it.
    baseline_dir : Path or None
        Where stored references live; ``None``: a ``baseline`` folder beside each test file.
    generate : bool
        Render every reference and store it (replacing what is stored).
    summary : sequence of {"html", "json"}
        Summary files to write at :meth:`finish` (thumbnails are made only when asked).
    strict : bool
        A check without an up-to-date stored reference fails (:class:`NoStoredReference`), after
        being checked against a fresh render as without it; a hypothesis test's examples, which
        store nothing, are exempt.
    """

    def __init__(self, rootdir, results_dir, baseline_dir=None, generate: bool = False, summary=(),
                 backend: str = "numba", strict: bool = False):
        self.rootdir = Path(rootdir)
        self.backend = backend  # renders references and their bounds: "numba" (the same bits) or "numpy"
        self.results_dir = Path(results_dir)
        self.baseline_dir = Path(baseline_dir) if baseline_dir is not None else None
        self.generate = generate
        self.summary = tuple(summary)
        self.strict = strict
        self.records: list[CheckRecord] = []
        #: ``(node id, test file path, driven by hypothesis)`` of the test now running, set by the plugin
        self.current: tuple[str, Path, bool] | None = None
        self._names: dict[str, set] = {}
        self._kept: dict[str, int] = {}  # key -> index in records of the record a hypothesis test's examples share
        self._pending: dict[str, tuple] = {}  # key -> the last failing example, reported at the test's end
        self.written: list[Path] = []  # the summary files, once written
        self._meshes: dict = {}  # mesh hashes by identity (scene_sha256's memo): the Armadillo is hashed once

    # ---- the folders ---------------------------------------------------------------------

    def start(self) -> None:
        """Remove the results of the previous session; refuse a folder that is not one."""
        if self.baseline_dir is not None and self.baseline_dir.exists() and not self.baseline_dir.is_dir():
            raise ValueError(f"--softraster-baseline-dir {self.baseline_dir} is a file, not a folder")
        d = self.results_dir
        if not d.exists():
            return
        if not d.is_dir():
            raise ValueError(f"--softraster-results-dir {d} is a file, not a folder")
        if not (d / MARKER).is_file() and any(d.iterdir()):
            raise ValueError(f"--softraster-results-dir {d} holds files that softraster did not write (no {MARKER} "
                             "file in it); name an empty or new folder, softraster replaces it at each session")
        shutil.rmtree(d)

    def _results(self) -> Path:
        if not self.results_dir.is_dir():
            self.results_dir.mkdir(parents=True, exist_ok=True)  # (pytest-xdist's workers share it)
            (self.results_dir / MARKER).write_text("written by softraster's pytest plugin; replaced at each session\n")
        return self.results_dir

    def _relative(self, path: Path) -> Path:
        try:
            return path.resolve().relative_to(self.rootdir.resolve())
        except ValueError:
            return Path(path.name)

    def baseline_stem(self, path: Path, nodeid: str, name: str | None) -> Path:
        """Where the check's baseline files go, without their suffixes (see the module docstring)."""
        test = nodeid.split("::", 1)[1] if "::" in nodeid else nodeid
        leaf = safe_name(test.replace("::", ".") + (f"-{name}" if name else ""))
        if self.baseline_dir is None:
            return path.parent / "baseline" / safe_name(path.stem) / leaf
        rel = self._relative(path).with_suffix("")
        return self.baseline_dir.joinpath(*(safe_name(p) for p in rel.parts)) / leaf

    def generate_command(self, path: Path, nodeid: str) -> str:
        """The command that stores the references of test ``nodeid`` (in ``path``), from any folder."""
        test = nodeid.split("::", 1)[1] if "::" in nodeid else None
        target = f"{path.resolve()}::{test}" if test else str(path.resolve())
        folder = f" --softraster-baseline-dir {shlex.quote(str(self.baseline_dir.resolve()))}" if self.baseline_dir else ""
        return f"pytest --softraster-generate{folder} {shlex.quote(target)}"

    def check_key(self, path: Path, nodeid: str, name: str | None) -> str:
        """The check's file-safe id: its results subfolder and thumbnail names."""
        test = nodeid.split("::", 1)[1] if "::" in nodeid else nodeid
        rel = ".".join(self._relative(path).with_suffix("").parts)
        return safe_name(f"{rel}.{test.replace('::', '.')}" + (f"-{name}" if name else ""))

    # ---- one check -----------------------------------------------------------------------

    def check(self, image, scene, *, name=None, origin="upper", subpixel_bits=8, max_unexplained=0, report_dir=None,
              width=None, height=None, mode=None):
        """Check ``image`` against ``scene`` in the current test; see :func:`assert_matches_reference`."""
        __tracebackhide__ = True
        from ..digest import scene_sha256

        if self.current is None:
            raise RuntimeError("softraster_check: call it inside a test")
        t0 = time.perf_counter()
        nodeid, path, examples = self.current
        if name is not None and (not isinstance(name, str) or not name):
            raise ValueError(f"name: expected a non-empty string, got {name!r}")
        used = self._names.setdefault(nodeid, set())
        if name in used and not examples:
            raise ValueError(f"this test already made a check named {name!r}: give each check in one test its own "
                             "name=... (it names the stored reference)")
        used.add(name)
        check = prepare_check(image, scene, origin, width, height, mode)
        label, scene = check.label, check.scene

        stem = self.baseline_stem(path, nodeid, name)
        if examples:  # hypothesis draws a new scene each time: nothing to store
            reference, how, note = render_reference(scene, subpixel_bits, self.backend), EXAMPLE, ""
        else:
            reference, how, note = self._reference(stem, scene, scene_sha256(scene, self._meshes), subpixel_bits, label)
        result = check.crosscheck(reference, subpixel_bits)
        ok = result.unexplained <= max_unexplained
        unstored = self.strict and how in (STALE, RENDERED)  # (never with generate, nor for examples)
        key = self.check_key(path, nodeid, name)
        record = CheckRecord(nodeid, name, key, label, scene.width, scene.height,
                             "passed" if ok and not unstored else "failed", how, note, result.counts, result.summary(), 0.0)
        report = None
        if not ok:
            folder = Path(report_dir) if report_dir is not None else self._results() / key
            if examples:
                # hypothesis fails many examples while it shrinks; the last is the one it reports:
                # diagnose and write that one only, when the test is over (end_test)
                self._pending[key] = (check, result, folder, record)
                report = folder / "index.html"
                record.diagnosis = []
            else:
                report, record.diagnosis = check.report(result, folder)
            record.report = self._link(report)
        if self._record(record, examples) and self.summary:
            self._thumbnails(record, result)
        record.seconds = time.perf_counter() - t0
        if unstored:
            problem = (f"the stored reference {stem}.png is stale: {note}" if how == STALE else
                       f"no stored reference for this check ({stem}.png and .npz)")
            message = (f"{problem}; --softraster-strict makes that a failure. Store it with: "
                       f"{self.generate_command(path, nodeid)}")
            if not ok:  # and the image's own verdict
                message += "\n" + str(check.mismatch(result, report, record.diagnosis))
            raise NoStoredReference(message)
        if how == STALE:
            warnings.warn(StaleReferenceWarning(
                f"the stored reference {stem}.png is stale: {note}; it was rendered afresh. Run pytest with "
                "--softraster-generate to store it again"), stacklevel=3)  # the test's line: test -> fixture -> here
        if not ok:
            causes = record.diagnosis or ["diagnosis: in the report, written for hypothesis' last failing example"]
            raise check.mismatch(result, report, causes)
        return result

    def _record(self, record: CheckRecord, examples: bool) -> bool:
        """Keep ``record`` (and say so); a hypothesis test's examples share one: the last failing, else the last."""
        at = self._kept.get(record.key) if examples else None
        if at is None:
            if examples:
                self._kept[record.key] = len(self.records)
            self.records.append(record)
            return True
        kept = self.records[at]
        record.examples = kept.examples + 1
        if kept.status == "failed" and record.status == "passed":
            kept.examples = record.examples
            return False
        self.records[at] = record
        return True

    def add_records(self, records: list[dict]) -> None:
        """Records made elsewhere (by pytest-xdist's workers, as :meth:`CheckRecord.to_dict`)."""
        self.records += [CheckRecord(**r) for r in records]

    def end_test(self) -> None:
        """After a test: diagnose and report the last failing example of each of its hypothesis checks."""
        pending, self._pending = self._pending, {}
        for check, result, folder, record in pending.values():
            _, record.diagnosis = check.report(result, folder)

    def _reference(self, stem: Path, scene, digest: str, subpixel_bits: int, label: str):
        """``(reference, how, note)``: stored, or rendered (and stored when generating)."""
        from .. import __version__
        from .baseline import current_baseline, save_baseline

        if self.generate:
            frame = render_reference(scene, subpixel_bits, self.backend)
            save_baseline(stem, frame.color, frame.covered, frame.tolerance, scene_hash=digest, version=__version__,
                          label=label, renderer=frame.renderer)
            return frame, GENERATED, ""
        stored, stale = current_baseline(stem, scene_hash=digest, subpixel_bits=subpixel_bits)
        if stored is not None:
            return stored, STORED, ""
        how, note = (RENDERED, "") if stale is None else (STALE, stale)
        return render_reference(scene, subpixel_bits, self.backend), how, note

    def _link(self, path: Path) -> str:
        """``path`` relative to the results folder where it lies inside it, else absolute."""
        try:
            return path.resolve().relative_to(self.results_dir.resolve()).as_posix()
        except ValueError:
            return str(path.resolve())

    def _absolute(self, link: str) -> Path:
        return self.results_dir / link if not Path(link).is_absolute() else Path(link)

    def _thumbnails(self, record: CheckRecord, result) -> None:
        from PIL import Image

        from ..crosscheck import class_map

        folder = self._results() / "thumbnails"
        folder.mkdir(exist_ok=True)
        pictures = [("thumbnail", result.other)] + ([("classes_thumbnail", class_map(result))] if record.status == "failed" else [])
        for field, img in pictures:
            im = Image.fromarray(img)
            im.thumbnail((THUMBNAIL_PX, THUMBNAIL_PX))
            target = folder / f"{record.key}{'-classes' if field == 'classes_thumbnail' else ''}.png"
            im.save(target, format="PNG")
            setattr(record, field, self._link(target))

    # ---- the session's end ---------------------------------------------------------------

    def finish(self) -> list[Path]:
        """Write the summary files asked for; return (and keep in :attr:`written`) their paths."""
        if self.summary:
            from .summary import write_summary

            self.written = write_summary(self.records, self._results(), self.summary)
        return self.written

    def terminal_lines(self) -> list[str]:
        """What the plugin prints at the end of the session."""
        if not self.records:
            return []
        n = len(self.records)
        failed = sum(r.status == "failed" for r in self.records)
        by = {k: sum(r.reference == k for r in self.records) for k in (STORED, GENERATED, STALE, RENDERED, EXAMPLE)}
        lines = [f"{plural(n, 'image check')}: {n - failed} passed, {failed} failed; references: "
                 f"{by[STORED]} stored, {by[GENERATED]} generated, {by[STALE]} stale, {by[RENDERED]} rendered (none stored)"
                 + (f", {plural(by[EXAMPLE], 'hypothesis test')} (every example rendered)"
                    if by[EXAMPLE] else "")]
        stale = [r for r in self.records if r.reference == STALE]
        if stale:
            lines.append(f"{len(stale)} stored reference{'s are' if len(stale) != 1 else ' is'} stale (rendered afresh):")
            lines += [f"  {r.test}{f' [{r.name}]' if r.name else ''}: {r.note}" for r in stale]
            lines.append("  run pytest with --softraster-generate to store them again")
        elif by[RENDERED]:
            lines.append("run pytest with --softraster-generate to store the references, so that later runs need not render them")
        if self.strict and (stale or by[RENDERED]):
            n_unstored = len(stale) + by[RENDERED]
            lines.append(f"--softraster-strict: {'that check fails' if n_unstored == 1 else f'those {n_unstored} checks fail'}"
                         " for want of an up-to-date stored reference")
        reports = [r for r in self.records if r.report]
        for r in reports[:10]:
            lines.append(f"failed: {r.test}{f' [{r.name}]' if r.name else ''}: report {self._absolute(r.report)}")
            if r.reference == EXAMPLE:
                lines += [f"  {line}" for line in r.diagnosis or ()]
        if len(reports) > 10:
            lines.append(f"... and {len(reports) - 10} more failed checks: see {self.results_dir}")
        lines += [f"summary: {p}" for p in self.written]
        return lines
