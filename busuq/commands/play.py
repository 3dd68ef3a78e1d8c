"""``busuq play FILE.rrd``: open a recording in the rerun viewer of the installed rerun-sdk.

The viewer is the ``rerun`` executable installed next to the Python interpreter (the
rerun-sdk's own, so versions match). With no display (neither ``DISPLAY`` nor
``WAYLAND_DISPLAY`` is set) the native viewer cannot start: the command says so in one line
on stderr, prints how to view the file on stdout, and exits with 0 (the file is fine;
nothing failed). ``--web`` serves the web viewer over HTTP instead, which needs no display.
A missing or unreadable file is an error (one line, exit code 2).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("play", help="open a .rrd recording in the rerun viewer",
                       description=__doc__)
    p.add_argument("file", help="the .rrd recording (from busuq record, evaluate --rrd, ...)")
    p.add_argument("--web", action="store_true",
                   help="serve the web viewer over HTTP (no display needed) instead of "
                        "opening the native viewer")
    p.set_defaults(func=run)


def rerun_executable() -> str:
    """Path of the installed rerun-sdk's ``rerun`` executable.

    Raises:
        FileNotFoundError: no ``rerun`` next to the interpreter nor on ``PATH``.
    """
    here = Path(sys.executable).parent / "rerun"
    if here.is_file() and os.access(here, os.X_OK):
        return str(here)
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("the rerun executable of rerun-sdk was not found next to "
                                f"{sys.executable} nor on PATH")
    return found


def has_display() -> bool:
    """True if a graphical session is available (``DISPLAY`` or ``WAYLAND_DISPLAY`` set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def check_recording(path: str | os.PathLike) -> Path:
    """Check that ``path`` is a readable rerun recording (``rerun.chunk.RrdReader``).

    Raises:
        FileNotFoundError: no such file.
        ValueError: a directory, or not a readable .rrd with a recording.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    if p.is_dir():
        raise ValueError(f"{p}: is a directory, expected an .rrd file")
    from rerun.chunk import RrdReader

    try:
        recordings = RrdReader(p).recordings()
    except Exception as exc:  # the reader raises its own exception types
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"{p}: not a readable rerun recording ({msg})") from None
    if not recordings:
        raise ValueError(f"{p}: the file holds no rerun recording")
    return p


def run(args: argparse.Namespace) -> int:
    path = check_recording(args.file)
    exe = rerun_executable()
    if args.web:
        return subprocess.call([exe, "--web-viewer", str(path)])
    if not has_display():
        print("busuq play: no display (neither DISPLAY nor WAYLAND_DISPLAY is set), not "
              "starting the viewer", file=sys.stderr)
        print(f"to view {path}: run `{exe} {path}` on a machine with a display, or "
              f"`busuq play --web {path}` here and open the address it prints in a browser")
        return 0
    return subprocess.call([exe, str(path)])
