"""Reading the text files users give busuq (CSV logs, road profiles, JSON configs).

Every such file is read as UTF-8 (a leading byte-order mark, as spreadsheet programs write,
is accepted and dropped). A file that is not UTF-8 — a CSV saved as Windows-1252 or
Latin-1 — is a ``ValueError`` that names the file, the row (line) and the byte, instead of
Python's bare ``'utf-8' codec can't decode byte 0x9e in position 4095``.

Example:
    >>> decode_text("time_s\\n1.0\\n".encode(), "log.csv")
    'time_s\\n1.0\\n'
    >>> try:
    ...     decode_text(b"time_s\\n1\\x9e\\n", "log.csv")
    ... except ValueError as exc:
    ...     print(exc)
    log.csv: row 2, byte 2: not UTF-8 text (byte 0x9e: invalid start byte); save the file as UTF-8
"""

from __future__ import annotations

import codecs
import json
import os
from pathlib import Path
from typing import Any

__all__ = ["decode_text", "read_text", "read_json"]


def decode_text(data: bytes, source: str, *, line_word: str = "row") -> str:
    """``data`` decoded as UTF-8 (an optional BOM dropped), or ``ValueError`` naming the place.

    Args:
        data: the file's bytes.
        source: the file's name as the user gave it (for the message).
        line_word: what a line is called in the message (``"row"`` for CSV, ``"line"``).

    Raises:
        ValueError: ``"{source}: {line_word} L, byte B: not UTF-8 text (byte 0x.. : reason)"``
            with L the 1-based line and B the 1-based byte within that line of the first
            byte that does not decode.
    """
    bom = len(codecs.BOM_UTF8) if data.startswith(codecs.BOM_UTF8) else 0
    try:
        return data[bom:].decode("utf-8")
    except UnicodeDecodeError as exc:
        start, end = bom + exc.start, bom + exc.end
        line = data.count(b"\n", 0, start) + 1
        column = start - (data.rfind(b"\n", 0, start) + 1) + 1
        bad = " ".join(f"0x{b:02x}" for b in data[start:end])
        what = "byte" if end - start == 1 else "bytes"
        raise ValueError(
            f"{source}: {line_word} {line}, byte {column}: not UTF-8 text ({what} {bad}: "
            f"{exc.reason}); save the file as UTF-8"
        ) from None


def read_text(path: str | os.PathLike, *, line_word: str = "row") -> str:
    """The text of the file ``path`` (UTF-8, see :func:`decode_text`); newlines kept as is.

    Raises:
        FileNotFoundError, IsADirectoryError, PermissionError: as :func:`open` does.
        ValueError: the file is not UTF-8 text (names file, line and byte).
    """
    return decode_text(Path(path).read_bytes(), str(path), line_word=line_word)


def read_json(path: str | os.PathLike) -> Any:
    """The JSON value in the file ``path``; errors name the file, the line and the column.

    Raises:
        FileNotFoundError, IsADirectoryError, PermissionError: as :func:`open` does.
        ValueError: not UTF-8 text, or not valid JSON.
    """
    text = read_text(path, line_word="line")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: line {exc.lineno}, column {exc.colno}: not valid JSON "
                         f"({exc.msg})") from None
