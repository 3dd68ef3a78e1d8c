"""The ``busuq`` command line: a thin front end over importable functions.

Every sub-command lives in :mod:`busuq.commands` and is listed in :data:`COMMANDS`.
Bad input (a ``ValueError`` or an ``OSError`` such as ``FileNotFoundError`` or an
unwritable output file, raised anywhere below) is reported as one line on stderr with exit
code 2, and nothing is written. A diverging simulation
(:class:`busuq.envs.model.SimulationDiverged`) is one line with exit code 3. A reader that
closes the pipe early (``busuq model --json | head -1``) ends the command quietly with exit
code 141 (128 + SIGPIPE, what a shell reports for a process ended by a closed pipe). Ctrl-C
(SIGINT) ends it with one line on stderr (what was kept, e.g. a training's checkpoint) and
exit code 130 (128 + SIGINT), no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from collections.abc import Sequence

from busuq import __version__

#: Sub-command modules under ``busuq.commands``, in the order ``--help`` lists them.
COMMANDS: tuple[str, ...] = (
    "model",
    "simulate",
    "uq",
    "design",
    "estimate",
    "record",
    "play",
    "train",
    "evaluate",
    "route",
)


#: Exit code when stdout is a pipe that the reader closed: 128 + SIGPIPE, as a shell reports.
EXIT_BROKEN_PIPE = 128 + int(signal.SIGPIPE)
#: Exit code of a command stopped by Ctrl-C: 128 + SIGINT, as a shell reports.
EXIT_INTERRUPTED = 128 + int(signal.SIGINT)


class CliError(Exception):
    """A command-line usage error: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse's own code)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """Build the full argument parser with every registered sub-command."""
    parser = _Parser(prog="busuq", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"busuq {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMANDS:
        module = importlib.import_module(f"busuq.commands.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``busuq`` console script. Returns the exit code."""
    try:
        try:
            return _dispatch(argv)
        finally:  # a closed pipe shows here, not as a traceback at interpreter exit
            sys.stdout.flush()
    except BrokenPipeError:
        _stdout_to_devnull()
        return EXIT_BROKEN_PIPE


def _stdout_to_devnull() -> None:
    """Point stdout at /dev/null, so the interpreter's last flush has nowhere to fail.

    The recipe of the Python documentation (``signal``: note on SIGPIPE). A stdout without a
    file descriptor (a test's capture buffer) is left as it is.
    """
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
    finally:
        os.close(devnull)


def _dispatch(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:  # Ctrl-C: one line (what was kept), no traceback
        detail = str(exc).replace("\n", " ").strip()
        print(f"busuq {args.command}: interrupted" + (f"; {detail}" if detail else ""),
              file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        raise
    except (CliError, ValueError, OSError) as exc:
        msg = str(exc).replace("\n", " ").strip() or type(exc).__name__
        print(f"busuq {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        model = sys.modules.get("busuq.envs.model")
        if model is not None and isinstance(exc, model.SimulationDiverged):
            print(f"busuq {args.command}: simulation diverged: {exc}", file=sys.stderr)
            return 3
        raise


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
