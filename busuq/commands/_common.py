"""Options shared by several sub-commands: the road, the bus parameters, output files,
``LO:HI`` pairs, and defaults and choices that the library defines.

Building the parser imports nothing heavy: a default or a list of choices that a library
module defines is a :class:`LibraryDefault` / :class:`LibraryChoices`, which imports that
module only when the value is needed (``--help``, a given option checked against its
choices, the command running).
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import math
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

#: ``--road`` choices: the kinds of :data:`busuq.envs.roads.ROAD_KINDS` (a test checks they
#: are the same; the parser does not import the roads module).
ROAD_CHOICES = ("sine", "paper-noise", "iso8608", "bump", "csv")


class LibraryDefault:
    """A parser default that a library module defines, read when it is first needed.

    ``str()`` of it is the library's value as an option would be written (argparse shows it
    for ``%(default)s`` in ``--help``); an option the user did not give keeps this object,
    and :func:`given` turns it into None, so that the library applies its own default.

    Args:
        module: the module that defines the value (imported on first use).
        get: ``module -> value``.
        show: ``value -> text`` (default ``str``).
    """

    def __init__(self, module: str, get: Callable[[Any], Any],
                 show: Callable[[Any], str] = str) -> None:
        self.module, self.get, self.show = module, get, show

    @property
    def value(self) -> Any:
        """The library's value."""
        return self.get(importlib.import_module(self.module))

    def __str__(self) -> str:
        return self.show(self.value)

    def __repr__(self) -> str:
        return f"LibraryDefault({self.module}: {self})"


class LibraryChoices:
    """A parser's choices that a library module defines, read when first needed (an option
    with these choices needs an explicit ``metavar``, or argparse lists them at once)."""

    def __init__(self, module: str, get: Callable[[Any], tuple[str, ...]]) -> None:
        self.module, self.get = module, get

    def _values(self) -> tuple[str, ...]:
        return tuple(self.get(importlib.import_module(self.module)))

    def __contains__(self, value: object) -> bool:
        return value in self._values()

    def __iter__(self) -> Iterator[str]:
        return iter(self._values())

    def __len__(self) -> int:
        return len(self._values())


def given(value: Any) -> Any:
    """An option's value, or None where it is the library's default (:class:`LibraryDefault`)."""
    return None if isinstance(value, LibraryDefault) else value


def given_options(**options: Any) -> dict[str, Any]:
    """The keyword arguments whose values the user gave (library defaults left out)."""
    return {k: v for k, v in options.items() if given(v) is not None}


def signature_default(function: Callable[..., Any], name: str) -> Any:
    """The default of keyword ``name`` in ``function``'s signature."""
    return inspect.signature(function).parameters[name].default


def show_pair(pair: tuple[float, float]) -> str:
    """``(lo, hi)`` written as the option ``LO:HI`` (``%g``)."""
    return f"{pair[0]:g}:{pair[1]:g}"


def add_params_arguments(parser: argparse.ArgumentParser) -> None:
    """``--preset NAME|FILE`` and repeated ``--set dotted.path=value``."""
    g = parser.add_argument_group("bus parameters")
    g.add_argument("--preset", default="table1",
                   help="preset name in assets/presets or a TOML file (default: table1)")
    g.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE",
                   help="override a parameter, e.g. --set front.damper.damping_n_s_per_m=9000")


def params_from_args(args: argparse.Namespace):
    """The :class:`~busuq.envs.params.BusParams` selected by ``--preset`` and ``--set``."""
    from busuq.envs.params import load_preset, with_overrides

    params = load_preset(args.preset)
    overrides: dict[str, Any] = {}
    for item in args.overrides:
        if "=" not in item:
            raise ValueError(f"--set {item!r}: expected PATH=VALUE")
        key, value = item.split("=", 1)
        try:
            overrides[key.strip()] = float(value)
        except ValueError:
            overrides[key.strip()] = value.strip()
    return with_overrides(params, overrides)


def add_road_arguments(parser: argparse.ArgumentParser, *, default: str = "sine") -> None:
    """The road options (``--road`` and the parameters of each kind)."""
    g = parser.add_argument_group("road")
    g.add_argument("--road", choices=ROAD_CHOICES, default=default,
                   help=f"road excitation (default: {default})")
    g.add_argument("--amplitude-m", type=float, default=0.05,
                   help="sine amplitude, m (default 0.05)")
    g.add_argument("--frequency-hz", type=float, default=1.0,
                   help="sine frequency, Hz (default 1)")
    g.add_argument("--rear-delay", action="store_true",
                   help="delay the rear wheels by wheelbase / speed (sine, paper-noise)")
    g.add_argument("--speed-mps", type=float, default=None,
                   help="vehicle speed, m/s (default: the paper's, roads.PAPER_SPEED_MPS)")
    g.add_argument("--iso-class", default="A", help="ISO 8608 class A-H (default A)")
    g.add_argument("--road-seed", type=int, default=None,
                   help="seed of a random road (default: --seed)")
    g.add_argument("--coefficient", choices=("consistent", "paper"), default="consistent",
                   help="Eq. 9 gain for --road paper-noise (default consistent)")
    g.add_argument("--bump-height-m", type=float, default=0.05, help="bump height, m")
    g.add_argument("--bump-length-m", type=float, default=2.0, help="bump length, m")
    g.add_argument("--bump-time-s", type=float, default=1.0,
                   help="time the front wheels reach the bump, s")
    g.add_argument("--csv", dest="road_csv", default=None,
                   help="road profile CSV for --road csv")


def speed_from_args(args: argparse.Namespace) -> float:
    """``--speed-mps``, else the paper's speed (:data:`busuq.envs.roads.PAPER_SPEED_MPS`)."""
    if args.speed_mps is not None:
        return args.speed_mps
    from busuq.envs.roads import PAPER_SPEED_MPS

    return PAPER_SPEED_MPS


def road_from_args(args: argparse.Namespace, params) -> Any:
    """Build the road of ``args`` for a bus with ``params`` (wheelbase), by
    :func:`busuq.envs.roads.make_road` (``--road`` is the road's kind)."""
    from busuq.envs.roads import ROAD_KINDS, make_road, rear_delay_s

    if args.road not in ROAD_KINDS:
        raise ValueError(f"--road {args.road!r} is unknown; known: {', '.join(ROAD_KINDS)}")
    wheelbase = params.wheelbase_m
    speed = speed_from_args(args)
    seed = args.road_seed if args.road_seed is not None else getattr(args, "seed", None)

    def delay() -> float | None:
        return rear_delay_s(wheelbase, speed) if args.rear_delay else None

    if args.road == "sine":
        kw = {"amplitude_m": args.amplitude_m, "frequency_hz": args.frequency_hz,
              "rear_delay_s": delay()}
    elif args.road == "paper-noise":
        kw = {"speed_mps": speed, "coefficient": args.coefficient, "rear_delay_s": delay(),
              "seed": seed}
    elif args.road == "iso8608":
        kw = {"iso_class": args.iso_class, "speed_mps": speed, "wheelbase_m": wheelbase,
              "seed": seed}
    elif args.road == "bump":
        kw = {"height_m": args.bump_height_m, "length_m": args.bump_length_m,
              "time_s": args.bump_time_s, "speed_mps": speed, "wheelbase_m": wheelbase}
    else:  # csv
        if not args.road_csv:
            raise ValueError("--road csv needs --csv FILE")
        kw = {"path": args.road_csv, "speed_mps": speed, "wheelbase_m": wheelbase}
    return make_road(args.road, **kw)


def positive(name: str, value: float, unit: str) -> float:
    """Validate a strictly positive finite option value
    (:func:`busuq.utils.validation.check_number`)."""
    from busuq.utils.validation import check_number

    return check_number(name, value, unit, 0.0, math.inf, lo_open=True, hi_open=True)


def add_dask_arguments(parser: Any, what: str) -> None:
    """``--workers N`` and ``--scheduler tcp://host:port``: run ``what`` on Dask."""
    parser.add_argument("--workers", type=int, default=None,
                        help=f"run {what} on a local Dask cluster of N worker processes")
    parser.add_argument("--scheduler", default=None,
                        help=f"run {what} on the Dask scheduler at tcp://host:port")


def dask_options(args: argparse.Namespace) -> dict[str, Any]:
    """``--workers`` / ``--scheduler`` checked (one of them, a count in 1-256, an address),
    as the keywords of :func:`busuq.uq.dask_client`."""
    workers, scheduler = args.workers, args.scheduler
    if workers is not None and scheduler is not None:
        raise ValueError("give --workers N or --scheduler tcp://host:port, not both")
    if workers is not None:
        from busuq.utils.validation import check_count

        check_count("--workers", workers, 1, 256)
    if scheduler is not None and not str(scheduler).startswith(("tcp://", "inproc://")):
        raise ValueError(f"--scheduler={scheduler!r} is not an address like tcp://host:port")
    return {"workers": workers, "scheduler": scheduler}


def json_object(option: str, text: str) -> dict[str, Any]:
    """The JSON object given to ``option``, or ValueError naming the option."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{option} is not valid JSON: {exc}") from None
    if not isinstance(value, dict):
        raise ValueError(f"{option} must be a JSON object")
    return value


def check_writable(path: str | Path, option: str) -> Path:
    """Fail early (before any work) if ``path``'s folder cannot be created or written."""
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{option} {p}: cannot create folder {parent}: {exc.strerror}") from exc
    import os

    if not os.access(parent, os.W_OK):
        raise ValueError(f"{option} {p}: folder {parent} is not writable")
    if p.is_dir():
        raise ValueError(f"{option} {p}: is a directory")
    return p


def check_new_file(path: str | Path, option: str) -> Path:
    """Fail early (before any work, creating nothing) if the file ``path`` cannot be
    written: it is a folder, a file stands where its folder would be, or that folder (or its
    nearest existing ancestor) does not take a new file; a file is created and deleted
    there to know (:func:`busuq.utils.atomic.check_writable`)."""
    from busuq.utils.atomic import check_writable as check

    return check(path, option)


def check_out_folder(path: str | Path, option: str) -> Path:
    """Fail early (before any work, creating nothing) if the output folder ``path`` cannot
    be written: a file of that name exists, or it (or its nearest existing ancestor) does
    not take a new file."""
    from busuq.utils.atomic import check_writable as check

    return check(path, option, folder=True)


def emit_json(obj: Any) -> None:
    """Print one strict JSON object on stdout (a missing value, NaN, as ``null``).

    The text is made before anything is printed: an object that cannot be written prints
    nothing (a ValueError), never half an object.
    """
    from busuq.utils.atomic import nan_to_none

    text = json.dumps(nan_to_none(obj), indent=2, allow_nan=False)
    sys.stdout.write(text + "\n")


def parse_pair(option: str, text: str, unit: str = "", *, example: str = "0.1:40",
               ordered: bool = True) -> tuple[float, float]:
    """``LO:HI`` as two finite floats (ValueError naming the option otherwise); with
    ``ordered``, ``LO < HI``."""
    parts = str(text).split(":")
    in_unit = f" in {unit}" if unit else ""
    if len(parts) != 2:
        raise ValueError(f"{option} {text!r}: expected LO:HI{in_unit}, e.g. {example}")
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise ValueError(f"{option} {text!r}: LO and HI must be numbers{in_unit}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{option} {text!r}: the bounds must be finite")
    if ordered and not lo < hi:
        raise ValueError(f"{option} {text!r}: the bounds are inverted or empty (need LO < HI)")
    return lo, hi


def add_mass_range_argument(parser: argparse.ArgumentParser, default_help: str) -> None:
    """``--mass-range LO:HI`` (kg), read by :func:`parse_mass_range`."""
    parser.add_argument("--mass-range", default=None, metavar="LO:HI",
                        help=f"mass range in kg, e.g. 12200:20000 ({default_help})")


def parse_mass_range(text: str | None, option: str = "--mass-range",
                     params: Any = None) -> tuple[float, float] | None:
    """``LO:HI`` in kg -> the validated range (inside the model's 5,000-40,000 kg); None ->
    None. ``params`` is only used for the message."""
    if text is None:
        return None
    from busuq.envs.mass_range import physical_mass_range

    pair = parse_pair(option, text, "kg", example="12200:20000", ordered=False)
    return physical_mass_range(pair, params, name=option)
