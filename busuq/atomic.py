"""Atomic file output shared by every busuq package: write a temporary file, then rename.

A reader never sees a half-written file and a failure leaves no partial file behind: the
temporary file lives in the target's folder (so the rename is atomic on POSIX) and is deleted
if anything raises before the rename. The file gets the permissions a plain ``open`` would
give it (``0o666`` less the umask), not the private ``0o600`` of a temporary file.

Example:
    >>> import json, tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "out.json"
    >>> with atomic_open(target) as fh:
    ...     json.dump({"ok": True}, fh)
    >>> json.loads(target.read_text())
    {'ok': True}
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_path", "atomic_open"]


def _umask() -> int:
    """The process umask (Linux: read from /proc, no race; else set and restore)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success.

    Use it with writers that take a file name (``savefig``, ``np.savez``, ``torch.save``).
    The folder of ``path`` is created if missing.

    Args:
        path: the final file.
        suffix: suffix of the temporary name (some writers choose a format by suffix).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", *, fsync: bool = False,
                **kwargs: Any) -> Iterator[IO]:
    """``open(path, mode)`` that only replaces ``path`` once the block finished without error.

    Args:
        path: the final file.
        mode: ``"w"`` (text, the default) or ``"wb"``.
        fsync: flush the data to disk before the rename (durable across a crash).
        **kwargs: passed to :func:`open` (e.g. ``newline=""``, ``encoding``).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode={mode!r} must be 'w' or 'wb'")
    with atomic_path(path) as tmp, open(tmp, mode, **kwargs) as fh:
        yield fh
        if fsync:
            fh.flush()
            os.fsync(fh.fileno())
