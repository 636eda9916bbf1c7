"""The command line's one rule for outputs, and its exit statuses.

The rule, the same for every subcommand:

* a subcommand writes a **file only where you name it** (``-o``, ``--heatmap``, ``--json``,
  an OUT argument); a file that exists is replaced only with ``--force``, and otherwise the
  command stops before doing any work (exit 3, nothing written);
* or it writes into a **folder of its own** (a cross-check report): the folder carries a
  marker file, :data:`REPORT_MARKER`, and the next run replaces the previous report in it;
  a non-empty folder without the marker is never written into (exit 3), so files that are
  not softraster's are never replaced.

Everything is written to temporary names first and renamed into place at the end, so a
failed or interrupted run leaves no half-written file and no half-written report.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import textwrap
from contextlib import contextmanager
from pathlib import Path

from ..fileio import current_umask

# exit statuses, the same for every subcommand
OK = 0
FAILED = 1  # the check ran and failed (images differ, unexplained pixels)
BAD_INPUT = 2  # also argparse's status for a bad command line
OUTPUT_EXISTS = 3
INTERRUPTED = 130  # Ctrl-C, as a shell reports SIGINT
TERMINATED = 143  # SIGTERM (kill, a job scheduler), as a shell reports it
CLOSED_PIPE = 141  # the reader of stdout went away (``| head``), as a shell reports SIGPIPE

#: the file that marks a folder as a softraster report (replaced by the next run)
REPORT_MARKER = ".softraster-report"

RULE_FILES = """\
outputs: only the files you name are written; a file that exists is replaced only with
--force, otherwise the command stops before any work (exit 3) and writes nothing. Files
are written atomically: a failed or interrupted run leaves none half-written."""

RULE_REPORT = f"""\
outputs: the report goes into a folder of its own, marked by a {REPORT_MARKER} file; the
next run replaces the previous report there. A folder that exists, is not empty and has
no marker is never written into (exit 3): your files in it are safe. The report is built
beside the folder and moved into place at the end, so a failed run leaves the old one."""


def exit_status_help(ok: str, failed: str | None = None, bad_input: str = "", exists: str | None = None) -> str:
    """The ``exit status:`` block of a subcommand's --help: every status it can return."""
    rows = [(OK, ok), (FAILED, failed),
            (BAD_INPUT, "bad input: " + (bad_input or "a wrong option or value") + "; the message says what"),
            (OUTPUT_EXISTS, exists and f"not written: {exists}"),
            (INTERRUPTED, "interrupted (Ctrl-C); nothing half-written is left"),
            (TERMINATED, "terminated (SIGTERM); nothing half-written is left"),
            (CLOSED_PIPE, "the reader of the output went away (e.g. '| head'); ends quietly")]
    lines = ["exit status:"]
    for status, text in rows:
        if text:
            lines += textwrap.wrap(text, 88, initial_indent=f"  {status:<4} ", subsequent_indent=" " * 7)
    return "\n".join(lines)


class OutputExistsError(FileExistsError):
    """An output the command would write exists and was not to be replaced (exit 3)."""


def check_new_files(outputs, force: bool) -> None:
    """Refuse, before any work, a set of output files that cannot or may not be written.

    ``outputs`` is ``[(path, what)]``, ``what`` a word for the message (``"heat-map"``).
    Raises ``ValueError`` for two outputs naming one file, ``IsADirectoryError`` /
    ``FileNotFoundError`` for a folder in the way or a missing parent folder, and
    :class:`OutputExistsError` for a file that exists without ``force``.
    """
    seen = {}
    for path, what in outputs:
        key = Path(path).resolve()
        if key in seen:
            raise ValueError(f"the {seen[key]} and the {what} would be the same file, {path}")
        seen[key] = what
    for path, what in outputs:
        path = Path(path)
        if path.is_dir():
            raise IsADirectoryError(f"{path} is a folder; name a file for the {what}")
        if path.exists() and not force:
            raise OutputExistsError(f"{path} exists; pass --force to replace it (nothing was written)")
        if not path.parent.is_dir():
            raise FileNotFoundError(f"cannot write {path}: folder {path.parent} does not exist")


def is_report_folder(folder: Path) -> bool:
    return (Path(folder) / REPORT_MARKER).is_file()


def check_report_folder(folder: Path) -> None:
    """Refuse, before any work, a report folder that is not softraster's to replace."""
    folder = Path(folder)
    if str(folder) == "-":
        raise ValueError("--report -: a report is a folder of files (index.html, PNGs, report.json), it cannot "
                         "go to stdout; name a folder, or pass --no-report to print only the verdict")
    if folder.exists() and not folder.is_dir():
        raise OutputExistsError(f"report folder {folder} is a file; name a folder")
    if Path.cwd().resolve().is_relative_to(folder.resolve()):
        raise ValueError(f"report folder {folder} is the current folder (or holds it): the next run replaces "
                         "the whole folder, so name a folder of its own, e.g. --report crosscheck-report")
    if folder.is_dir() and any(folder.iterdir()) and not is_report_folder(folder):
        raise OutputExistsError(
            f"report folder {folder} is not empty and is not a softraster report (no {REPORT_MARKER} file): "
            "it is left alone; name a new or empty folder with --report"
        )
    if not folder.parent.is_dir():
        raise FileNotFoundError(f"cannot write the report {folder}: folder {folder.parent} does not exist")


@contextmanager
def report_folder(folder: Path, what: str):
    """Yield a new, empty, marked folder beside ``folder``; on success it replaces ``folder``.

    ``folder`` must have passed :func:`check_report_folder`. On any exception the new folder
    is removed and ``folder`` (a previous report, say) is left as it was.
    """
    folder = Path(folder)
    check_report_folder(folder)
    folder = folder.resolve()  # '..' and the like have no name of their own to rename
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".partial", dir=folder.parent))
    try:
        (tmp / REPORT_MARKER).write_text(f"softraster {what}: this folder is replaced by the next run\n",
                                         encoding="utf-8")
        yield tmp
        os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp makes it private; give it a plain mkdir's mode
        if folder.exists():
            check_report_folder(folder)  # still ours (nothing moved in while we worked)
            old = folder.with_name(f".{folder.name}.old-{os.getpid()}")
            folder.rename(old)
            try:
                tmp.rename(folder)
            except BaseException:
                old.rename(folder)  # put the previous report back
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
