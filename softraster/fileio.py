"""Files in and out: inputs opened only when they are regular files; outputs written to a
temporary file beside the target and committed in one step.

Inputs (:func:`open_input`): a FIFO, a device or a folder named as an input is refused at once
(opening it could block forever, or read without end); a path with a NUL byte or a name too
long for the file system is a :class:`~softraster.errors.PathError`, like any other unusable
path, and a missing file stays ``FileNotFoundError``.

Outputs (:func:`atomic_outputs`): a run that fails half-way never leaves a half-written file or
a temporary, and nothing the user had is replaced unless they asked for it (``overwrite=True``,
the CLI's ``--force``). Without ``overwrite`` the commit is a hard link of the temporary onto
the target, which fails if the target exists, so of two runs racing for one name exactly one
succeeds. SIGINT and SIGTERM are held off while a temporary is created and while it is
committed (:func:`_signals_held`), so an interrupt lands where the cleanup runs.
"""

from __future__ import annotations

import errno
import os
import signal
import stat
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

from .errors import PathError

_HELD_SIGNALS = {signal.SIGINT, signal.SIGTERM}
_NO_LINKS = {errno.EPERM, errno.EXDEV, errno.EMLINK, errno.ENOTSUP, errno.EOPNOTSUPP, errno.ENOSYS}


def check_path(path, what: str = "file") -> Path:
    """``path`` as a ``Path``, or :class:`PathError` if no file can have that name.

    Checks what the operating system would reject with a confusing message: a NUL byte
    (``ValueError: embedded null byte``) and a component longer than the file system allows
    (``OSError: File name too long``).
    """
    text = os.fsdecode(path) if isinstance(path, (str, bytes, os.PathLike)) else None
    if text is None:
        raise PathError(f"{what}: expected a path, got {type(path).__name__} {path!r}")
    if "\0" in text:
        raise PathError(f"{what}: the path {text!r} contains a NUL byte")
    for part in Path(text).parts:
        if len(os.fsencode(part)) > 255:  # NAME_MAX on every file system this runs on
            raise PathError(f"{what}: the name {part[:40]!r}... is {len(os.fsencode(part))} bytes, longer than the 255 a file name may have")
    return Path(text)


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device")):  # fmt: skip
        if test(mode):
            return name
    return "not a regular file"


def current_umask() -> int:
    """The process's file-creation mask (reading it means setting it, so it is set back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def open_input(path, what: str = "file"):
    """Open ``path`` for reading in binary mode if it is a regular file.

    The file is opened with ``O_NONBLOCK`` (so a FIFO with no writer does not block the open)
    and checked with ``fstat`` on the open descriptor (so it cannot be swapped between the
    check and the read). Returns an open binary file object; the caller closes it.

    Raises
    ------
    PathError
        Not a regular file, or a path no file can have (see :func:`check_path`).
    FileNotFoundError
        ``path`` does not exist (the message is ``PATH: no such file``).
    PermissionError
        As ``open`` raises it.
    """
    path = check_path(path, what)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file") from None
    except OSError as exc:
        if exc.errno == errno.ENAMETOOLONG:
            raise PathError(f"{what}: {path}: the path is too long for the file system") from None
        raise
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise PathError(f"{what}: {path} is {_kind(mode)}, not a regular file")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_input(path, what: str = "file") -> bytes:
    """The bytes of ``path``, read through :func:`open_input` (and raising what it raises)."""
    with open_input(path, what) as f:
        return f.read()


@contextmanager
def _signals_held():
    """Defer SIGINT and SIGTERM to the end of a step that must not be cut in two.

    Python runs signal handlers in the main thread only, between bytecodes; here they are
    swapped for one that notes the signal, and the noted signals are handed to the real
    handlers on exit (``KeyboardInterrupt`` for SIGINT, the CLI's exception for SIGTERM).
    A signal mask would not do: the kernel hands a process's signal to any thread that does
    not block it (NumPy's BLAS threads), and the main thread then runs the handler anyway.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # no handler runs in this thread
        return
    noted = []
    previous = {}
    try:
        for signum in _HELD_SIGNALS:
            previous[signum] = signal.signal(signum, lambda signum, frame: noted.append(signum))
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in dict.fromkeys(noted):
            handler = previous[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), signum)  # the default action, now that it is back


def _commit(tmp: Path, path: Path, overwrite: bool) -> None:
    """Move ``tmp`` onto ``path`` in one step; without ``overwrite`` never replace a file."""
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)  # fails with EEXIST if path exists, whoever made it a moment ago
    except FileExistsError:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it") from None
    except OSError as exc:
        if exc.errno not in _NO_LINKS:
            raise
        # a file system without hard links: reserve the name exclusively, then replace it
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except FileExistsError:
            raise FileExistsError(f"{path} exists; pass overwrite=True to replace it") from None
        os.replace(tmp, path)
        return
    os.unlink(tmp)


@contextmanager
def atomic_outputs(paths, overwrite: bool = True):
    """Yield one temporary path per target (same folder, same suffix); commit them all on success.

    Raises ``FileExistsError`` up front when a target exists and ``overwrite`` is false,
    ``FileNotFoundError`` when a target's folder does not exist, :class:`PathError` for a
    path no file can have. On any exception (SIGTERM too, where the CLI turns it into one)
    every temporary is removed and no target is touched; if committing a later target fails
    (say another process created it meanwhile), the targets this call already created are
    removed again, so the outputs appear all together or not at all. (A target replaced under
    ``overwrite`` cannot be given back.)
    """
    targets = [check_path(p, "output") for p in paths]
    for path in targets:
        if not overwrite and os.path.lexists(path):
            raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
        if not path.parent.is_dir():
            raise FileNotFoundError(f"cannot write {path}: folder {path.parent} does not exist")
    temps: list[Path] = []
    created: list[Path] = []
    try:
        for path in targets:
            with _signals_held():  # the name is recorded before an interrupt can land
                fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix or ".tmp", dir=path.parent)
                temps.append(Path(tmp))
            os.close(fd)
        yield list(temps)
        # mkstemp makes the file private (0600); give it the mode a plain open() would
        umask = current_umask()
        with _signals_held():
            for tmp, path in zip(temps, targets):
                os.chmod(tmp, 0o666 & ~umask)
                _commit(tmp, path, overwrite)
                created.append(path)
    except BaseException:
        with _signals_held():
            if not overwrite:
                for path in created:
                    path.unlink(missing_ok=True)
            for tmp in temps:
                tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_output(path, overwrite: bool = True):
    """:func:`atomic_outputs` for one target: yield its temporary path."""
    with atomic_outputs([path], overwrite) as (tmp,):
        yield tmp


def write_bytes_atomic(path, data: bytes, overwrite: bool = True) -> None:
    with atomic_output(path, overwrite) as tmp:
        tmp.write_bytes(data)


#: Time stamp of every member of :func:`npz_bytes` (numpy's ``savez`` dates them now).
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def npz_bytes(arrays: dict) -> bytes:
    """``numpy.savez_compressed`` of ``{name: array}``, as bytes that depend on the arrays alone.

    Written member by member with a fixed time stamp, so equal arrays give equal bytes (equal
    hashes, no churn under version control); ``numpy.load`` reads it. 0-d arrays stay 0-d.
    """
    import io
    import zipfile

    import numpy as np

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, a in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.asarray(a, order="C"), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, member.getvalue())
    return buf.getvalue()
