"""Atomic file output shared by every busuq package: write a temporary file, then rename.

A reader never sees a half-written file and a failure leaves no partial file behind: the
temporary file lives in the target's folder (so the rename is atomic on POSIX) and is deleted
if anything raises before the rename. The file gets the permissions a plain ``open`` would
give it (``0o666`` less the umask), not the private ``0o600`` of a temporary file.

- :func:`atomic_path` / :func:`atomic_open`: one file, by name or as an open file;
- :func:`write_text` / :func:`write_json`: one file from a string or a JSON value (strict
  JSON; :func:`nan_to_none` writes a missing value as ``null``);
- :class:`PendingFile`: one file opened and finished in separate calls;
- :func:`write_files`: several files that appear together or not at all (a report and its
  figures);
- :func:`interrupts_deferred`: files in several folders written as one step (a training
  run's checkpoint, log and policy) that Ctrl-C or SIGTERM cannot cut between two files;
- :func:`check_writable`: an output path checked before any work, nothing created.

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
import errno
import json
import math
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import IO, Any

__all__ = ["PendingFile", "atomic_open", "atomic_path", "check_writable", "interrupts_deferred",
           "jsonable", "nan_to_none", "write_bytes", "write_files", "write_json", "write_npz",
           "write_text"]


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


#: errnos of a failed write that names no file (``write``/``flush``/``close`` of the data).
_WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO})


def _as_target_error(exc: OSError, target: Path, tmp: str | None = None) -> OSError:
    """``exc`` re-addressed to the file the caller asked for instead of the temporary one.

    The temporary name (``.x.csv.ab12cd.tmp``) means nothing to the user who gave ``x.csv``:
    an error that names it is re-raised, same class and errno, naming ``target``. With
    ``tmp`` given (the caller's block ran), an error that names no file is re-addressed only
    if it is a failure to write data (disk full, quota, file too large, read-only, I/O
    error), and an error about any other file (a writer that also reads an input) is
    returned unchanged.
    """
    names = {n if isinstance(n, (int, str)) else os.fsdecode(n)
             for n in (exc.filename, exc.filename2) if n is not None}
    if tmp is not None:
        if names and not names <= {tmp, str(target)}:
            return exc
        if not names and exc.errno not in _WRITE_ERRNOS:
            return exc
    return type(exc)(exc.errno, exc.strerror or str(exc), str(target))


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success.

    Use it with writers that take a file name (``savefig``, ``np.savez``, ``torch.save``).
    The folder of ``path`` is created if missing. An ``OSError`` about the temporary file
    (the folder is not writable, the disk is full, the rename fails) names ``path``, the
    file the caller gave, not the temporary name.

    Args:
        path: the final file.
        suffix: suffix of the temporary name (some writers choose a format by suffix).

    Raises:
        OSError: (the same subclass and errno as the failure) naming ``path``.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)  # an error names the user's folder
    try:  # the only file involved here is the temporary one
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.",
                                   suffix=suffix)
        os.close(fd)
    except OSError as exc:
        raise _as_target_error(exc, target) from None
    try:
        try:
            yield Path(tmp)
            os.chmod(tmp, 0o666 & ~_umask())
            os.replace(tmp, target)
        except OSError as exc:
            err = _as_target_error(exc, target, tmp)
            if err is exc:
                raise
            raise err from None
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


class _Discarded(Exception):
    """Sent into :func:`atomic_path` to discard its file (never escapes)."""


class PendingFile:
    """:func:`atomic_path` for writers that open and finish in separate calls.

    A temporary file is created next to ``path`` at construction (``tmp``); :meth:`commit`
    renames it onto ``path`` (with the usual permissions), :meth:`discard` deletes it and
    leaves any existing ``path`` untouched. Errors name ``path``, as in :func:`atomic_path`.

    Example:
        >>> import tempfile, pathlib
        >>> target = pathlib.Path(tempfile.mkdtemp()) / "run.bin"
        >>> pending = PendingFile(target)
        >>> _ = pending.tmp.write_bytes(b"data")
        >>> pending.commit()
        >>> target.read_bytes()
        b'data'
    """

    def __init__(self, path: str | os.PathLike, *, suffix: str = ".tmp") -> None:
        self.path = Path(path)
        self._cm = atomic_path(self.path, suffix=suffix)
        self.tmp: Path = self._cm.__enter__()
        self._open = True

    def commit(self) -> None:
        """Rename the temporary file onto ``path`` (once; later calls do nothing)."""
        if self._open:
            self._open = False
            self._cm.__exit__(None, None, None)

    def discard(self) -> None:
        """Delete the temporary file; ``path`` is left as it was (once)."""
        if self._open:
            self._open = False
            self._cm.__exit__(_Discarded, _Discarded(), None)


def write_text(path: str | os.PathLike, text: str, *, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_open(path, encoding=encoding) as fh:
        fh.write(text)
    return Path(path)


def nan_to_none(obj: Any) -> Any:
    """``obj`` with every non-finite float (NaN, +-inf) replaced by None, recursively
    through dicts, lists and tuples (tuples become lists): strict JSON has no NaN, and a
    missing value is ``null``.

    Example:
        >>> nan_to_none({"loss": float("nan"), "log": [1.5, float("inf")]})
        {'loss': None, 'log': [1.5, None]}
    """
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [nan_to_none(v) for v in obj]
    return obj


def jsonable(obj: Any, *, non_finite: str = "null", _path: str = "") -> Any:
    """``obj`` as JSON types, recursively: dict keys as str, tuples and NumPy arrays as
    lists, NumPy scalars as Python numbers and bools.

    ``non_finite``: what a NaN or an infinite float becomes: ``"null"`` (None: a missing
    value) or ``"raise"`` (a ValueError naming where it is: a number that should exist).

    Example:
        >>> import numpy as np
        >>> jsonable({"x": np.arange(2), 3: (np.float64(0.5), np.bool_(True)),
        ...           "gap": float("nan")})
        {'x': [0, 1], '3': [0.5, True], 'gap': None}
    """
    if non_finite not in ("null", "raise"):
        raise ValueError(f"non_finite={non_finite!r}: expected 'null' or 'raise'")
    if isinstance(obj, dict):
        return {str(k): jsonable(v, non_finite=non_finite, _path=f"{_path}[{k!r}]")
                for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, non_finite=non_finite, _path=f"{_path}[{i}]")
                for i, v in enumerate(obj)]
    if hasattr(obj, "tolist") and hasattr(obj, "dtype"):  # a NumPy array or scalar
        return jsonable(obj.tolist(), non_finite=non_finite, _path=_path)
    if isinstance(obj, float) and not math.isfinite(obj):
        if non_finite == "raise":
            raise ValueError(f"a non-finite value {obj!r} at {_path or 'the top'}: "
                             f"strict JSON has none")
        return None
    return obj


def write_npz(path: str | os.PathLike, **arrays: Any) -> Path:
    """Write ``arrays`` as a compressed ``.npz`` to ``path`` exactly (NumPy appends no
    suffix: the archive is built in memory), atomically; returns the path."""
    import io

    import numpy as np

    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return write_bytes(path, buf.getvalue())


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)
    return Path(path)


def write_json(path: str | os.PathLike, obj: Any, *, indent: int = 2) -> Path:
    """Write ``obj`` as indented strict JSON (a NaN is a ValueError, nothing written; pass
    :func:`nan_to_none` of it where NaN means a missing value; a final newline) to ``path``
    atomically; returns the path."""
    return write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")


def write_files(folder: str | os.PathLike,
                writers: Mapping[str, Callable[[Path], None]]) -> list[str]:
    """Write several files into ``folder`` together: all of them or none.

    Every writer is called with a path in a staging folder inside ``folder`` (hidden,
    ``.busuq-stage-*``) and writes its file there; only when every writer has succeeded are
    the files renamed into place (each rename atomic) with the usual permissions. On an
    error of a writer the staging folder is removed and ``folder`` keeps its previous
    contents (a failing rename, after every file was written, leaves the files renamed
    before it in place); an ``OSError`` about a staged file names the file in ``folder``.

    Args:
        folder: the output folder (created).
        writers: file name (no folder part) -> ``writer(path)``.

    Returns:
        The file names written, in the order given.

    Raises:
        ValueError: a name with a folder part, or empty.
    """
    out = Path(folder)
    for name in writers:
        if not name or Path(name).name != name or name in (".", ".."):
            raise ValueError(f"write_files: {name!r} is not a plain file name")
    out.mkdir(parents=True, exist_ok=True)
    try:
        stage = Path(tempfile.mkdtemp(prefix=".busuq-stage-", dir=out))
    except OSError as exc:
        raise _as_target_error(exc, out) from None
    try:
        for name, writer in writers.items():
            try:
                writer(stage / name)
            except OSError as exc:
                err = _as_target_error(exc, out / name, str(stage / name))
                if err is exc:
                    raise
                raise err from None
        mode = 0o666 & ~_umask()
        for name in writers:
            try:
                os.chmod(stage / name, mode)
                os.replace(stage / name, out / name)
            except OSError as exc:
                raise _as_target_error(exc, out / name) from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return list(writers)


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (``.`` for a relative path's start)."""
    p = path
    while not p.exists():
        if p.parent == p:
            break
        p = p.parent if str(p.parent) else Path(".")
        if str(p) == ".":
            break
    return p


def check_writable(path: str | os.PathLike, name: str, *, folder: bool = False) -> Path:
    """Check, before any work, that ``path`` can be written; nothing is created.

    ``path`` is a file to write (``folder=False``: it must not be a folder) or a folder to
    write into (``folder=True``: it must not be a file). Its nearest existing ancestor must
    be a folder in which a file can be created: a temporary file is made and deleted
    there, so a read-only file system or a folder the user may not write is found even
    where the permission bits say otherwise (root on a read-only mount, ``/proc``).

    Args:
        path: the output file or folder.
        name: the argument or option that gave it, for the message (``out``, ``--out``).

    Raises:
        ValueError: ``"{name} {path}: ..."`` naming what is in the way.
    """
    p = Path(path)
    if folder and p.exists() and not p.is_dir():
        raise ValueError(f"{name} {p}: is a file, not a folder")
    if not folder and p.is_dir():
        raise ValueError(f"{name} {p}: is a folder, not a file")
    base = p if folder else (p.parent if str(p.parent) else Path("."))
    here = _nearest_existing(base)
    if not here.is_dir():
        raise ValueError(f"{name} {p}: {here} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=here, prefix=".busuq-probe-")
    except OSError as exc:
        raise ValueError(f"{name} {p}: folder {here} is not writable "
                         f"({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)
    return p


#: The signals :func:`interrupts_deferred` holds: Ctrl-C and a polite kill.
_DEFERRED_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Hold SIGINT (Ctrl-C) and SIGTERM until the block has finished, then deliver them.

    For several files that must agree (a training run's checkpoint, its progress log, its
    policy and config): each is written atomically, and an interrupt between two of them
    would leave them telling different stories. A signal that arrives in the block is
    delivered when it ends, to the handler the process had (``KeyboardInterrupt`` for
    Ctrl-C, the default action of SIGTERM: the process ends, its files complete). Outside
    the main thread (where Python sets no handlers) the block runs as it is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def hold(signum: int, _frame: Any) -> None:
        pending.append(signum)

    previous = {}
    for sig in _DEFERRED_SIGNALS:
        handler = signal.getsignal(sig)
        if handler is None:  # set outside Python: cannot be restored, leave it
            continue
        previous[sig] = handler
        signal.signal(sig, hold)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for sig in dict.fromkeys(pending):
            signal.raise_signal(sig)
