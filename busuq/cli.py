"""The ``busuq`` command line: a thin front end over importable functions.

Every sub-command lives in :mod:`busuq.commands` and is listed in :data:`COMMANDS`.
Bad input (a ``ValueError`` or ``FileNotFoundError`` raised anywhere below) is reported
as one line on stderr with exit code 2, and nothing is written. A diverging simulation
(:class:`busuq.envs.model.SimulationDiverged`) is one line with exit code 3.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from busuq import __version__

#: Sub-command modules under ``busuq.commands``, in the order ``--help`` lists them.
COMMANDS: tuple[str, ...] = (
    "model",
    "simulate",
    "uq",
    "estimate",
    "record",
    "play",
    "train",
    "evaluate",
)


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
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (CliError, ValueError, FileNotFoundError, PermissionError, IsADirectoryError) as exc:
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
