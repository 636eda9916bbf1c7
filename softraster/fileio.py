"""Writing output files safely: to a temporary file beside the target, then one rename.

A render that fails half-way never leaves a half-written PNG, and nothing the user had is
replaced unless they asked for it (``overwrite=True``, the CLI's ``--force``).
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_output(path, overwrite: bool = True):
    """Yield a temporary path in ``path``'s folder; rename it onto ``path`` on success.

    Raises ``FileExistsError`` up front when ``path`` exists and ``overwrite`` is false.
    On any exception the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"cannot write {path}: folder {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix or ".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp makes the file private (0600); give it the mode a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_bytes_atomic(path, data: bytes, overwrite: bool = True) -> None:
    with atomic_output(path, overwrite) as tmp:
        tmp.write_bytes(data)
