"""Atomic file writes that follow the process umask.

A file is written to a fresh hidden temporary name next to its target and
renamed over it, so a reader never sees half a file and an interrupted write
leaves the old file (or none).  The temporary file is created with
``os.open(..., 0o666)``, so the kernel applies the umask exactly as for any
other file the user creates (``0644`` under the usual umask ``022``, ``0600``
under ``077``); ``tempfile.mkstemp`` would always give ``0600``.

Every file shoal writes goes through these helpers: the run outputs
(:mod:`shoal.io.outputs`), the figures, the reports and the sweep store
(:mod:`shoal.io.store`).
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

#: How the temporary file of ``NAME`` is named: ``.NAME.<random hex>.tmp`` (hidden, in the same directory).
TEMP_PREFIX = "."
TEMP_SUFFIX = ".tmp"
_TRIES = 100


def temp_name(path: Path) -> Path:
    """A fresh temporary path next to ``path`` (not created)."""
    return path.with_name(f"{TEMP_PREFIX}{path.name}.{secrets.token_hex(6)}{TEMP_SUFFIX}")


def atomic_write_bytes(path: Path | str, data: bytes, *, fsync: bool = False) -> None:
    """Write ``data`` to ``path`` atomically, with the permissions the umask gives.

    Parameters
    ----------
    path
        Target file; its parent directories are created.
    data
        The whole content.
    fsync
        Flush the data to disk before the rename (the sweep store's parts must
        survive a crash of the machine; run outputs need not).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> atomic_write_bytes(d / "a.bin", b"xyz")
    >>> (d / "a.bin").read_bytes()
    b'xyz'
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    for _ in range(_TRIES):
        tmp = temp_name(target)
        try:
            fd = os.open(tmp, flags, 0o666)
        except FileExistsError:
            continue
        break
    else:  # pragma: no cover - 100 collisions of 48 random bits
        raise FileExistsError(f"cannot create a temporary file next to {target}")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path | str, text: str) -> None:
    """Write ``text`` (UTF-8, newlines as given) to ``path`` atomically; see :func:`atomic_write_bytes`."""
    atomic_write_bytes(path, text.encode("utf-8"))
