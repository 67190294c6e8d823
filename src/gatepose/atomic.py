"""Atomic file writes: a killed job never leaves a half-written file behind.

Every writer goes through :func:`atomic_path`: the content goes to a temp file in the
target's folder (same file system, so ``os.replace`` is atomic) whose name carries the
process and thread id (parallel writers never share one), and replaces the target only
once it is complete; on any error the temp file is removed.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text", "ensure_writable_dir",
           "ensure_writable_parent"]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[str]:
    """Yield a temp path to write to; on success it replaces ``path``, else it is deleted.

    Plain string paths on purpose: labelling calls this thousands of times per flight.
    """
    path = os.fspath(path)
    head, tail = os.path.split(path)
    if head:
        os.makedirs(head, exist_ok=True)
    tmp = os.path.join(head, f".{tail}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8, ``\\n`` line ends) to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as f:
        f.write(text)
    return Path(path)


def ensure_writable_dir(path: str | os.PathLike, flag: str = "--out") -> Path:
    """Check, before any work, that the folder ``path`` exists or can be created and is
    writable; ConfigError naming ``flag`` and the path if not. Creates nothing.

    The nearest existing ancestor must be a writable, searchable folder (``os.access``);
    a regular file in the way, a read-only folder or a missing drive all fail here instead
    of as a ``PermissionError`` after the job has run.
    """
    return _check_writable(Path(path), Path(path), flag)


def ensure_writable_parent(path: str | os.PathLike, flag: str = "--out") -> Path:
    """:func:`ensure_writable_dir` for an output that is a file or a folder of its own
    (an MCAP file or a bag directory): its parent folder must exist or be creatable and be
    writable (the output is written beside it and moved into place); the message names
    ``path``."""
    p = Path(path)
    _check_writable(p.absolute().parent, p, flag)
    return p


def _check_writable(p: Path, shown: Path, flag: str) -> Path:
    from gatepose.errors import ConfigError

    probe = p.absolute()
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        what = "is a file, not a folder" if probe == p.absolute() else f"cannot be created: {probe} is a file"
        raise ConfigError(f"{flag} {shown}: {what}")
    if not os.access(probe, os.W_OK | os.X_OK):
        where = "" if probe == p.absolute() else f" (its nearest existing folder {probe} is read-only)"
        raise ConfigError(f"{flag} {shown}: folder not writable{where}; pass a writable {flag}")
    return p
